//! `Default` values of the world description: the `meadow` numbers (see `worlds/meadow.toml`).

use super::desc::*;

impl Default for WorldDesc {
    fn default() -> Self {
        WorldDesc {
            name: "meadow".into(),
            seed: 1,
            size_m: [80.0, 80.0],
            terrain: TerrainDesc::default(),
            ground: GroundDesc::default(),
            vegetation: VegetationDesc::default(),
            obstacles: ObstaclesDesc::default(),
            path: PathDesc::default(),
            lighting: LightingDesc::default(),
        }
    }
}

impl Default for TerrainDesc {
    fn default() -> Self {
        TerrainDesc {
            grid_m: 0.1,
            tilt: [0.03, 0.0],
            amplitude_m: 1.2,
            wavelength_m: 30.0,
            octaves: 4,
            persistence: 0.45,
            lacunarity: 2.0,
            ridge_amplitude_m: 0.0,
            ridge_wavelength_m: 20.0,
            bump_amplitude_m: 0.04,
            bump_wavelength_m: 0.8,
        }
    }
}

impl Default for GroundDesc {
    fn default() -> Self {
        GroundDesc {
            litter_cover: 0.05,
            gravel_cover: 0.0,
            patch_wavelength_m: 3.0,
            pavement_half_width_m: 0.0,
        }
    }
}

impl Default for VegetationDesc {
    fn default() -> Self {
        VegetationDesc {
            height_m: [0.25, 0.7],
            height_wavelength_m: 6.0,
            gap_cover: 0.08,
            gap_wavelength_m: 4.0,
            density: [0.5, 1.0],
            density_wavelength_m: 5.0,
            blade_density_per_m2: 900.0,
            blade_radius_m: 0.0025,
            blade_lean: 0.3,
            dry_cover: 0.25,
            bushes_per_100m2: 0.3,
            bush_radius_m: [0.4, 0.9],
            bush_height_m: [0.6, 1.1],
            bush_density: 1.0,
            flower_height_m: [0.3, 0.6],
            flower_share: 0.7,
            flower_head_length: 0.25,
        }
    }
}

impl Default for ObstaclesDesc {
    fn default() -> Self {
        ObstaclesDesc {
            path_clearance_m: 0.9,
            trees: TreesDesc::default(),
            rocks: RocksDesc::default(),
            fences: FencesDesc::default(),
            walls: WallsDesc::default(),
            kerbs: KerbsDesc::default(),
            stairs: StairsDesc::default(),
        }
    }
}

impl Default for TreesDesc {
    fn default() -> Self {
        TreesDesc {
            per_100m2: 0.05,
            radius_m: [0.15, 0.4],
            height_m: [6.0, 14.0],
            taper: 0.6,
            crown_cover: 0.0,
            crown_height_m: 6.0,
            crown_wavelength_m: 3.0,
        }
    }
}

impl Default for RocksDesc {
    fn default() -> Self {
        RocksDesc {
            per_100m2: 0.3,
            radius_m: [0.15, 0.5],
            flatness: [0.4, 0.8],
            buried: 0.4,
        }
    }
}

impl Default for FencesDesc {
    fn default() -> Self {
        FencesDesc {
            count: 0,
            length_m: [6.0, 15.0],
            offset_m: [1.5, 3.0],
            post_spacing_m: 2.0,
            post_width_m: 0.1,
            height_m: 1.1,
            rails: 2,
            rail_thickness_m: 0.06,
            mesh_fraction: 0.5,
            mesh_cell_m: 0.1,
            mesh_wire_m: 0.006,
        }
    }
}

impl Default for WallsDesc {
    fn default() -> Self {
        WallsDesc {
            count: 0,
            length_m: [4.0, 10.0],
            height_m: [0.6, 2.0],
            thickness_m: 0.25,
            offset_m: [1.5, 4.0],
        }
    }
}

impl Default for KerbsDesc {
    fn default() -> Self {
        KerbsDesc {
            count: 0,
            length_m: [5.0, 20.0],
            height_m: 0.15,
            width_m: 0.15,
            offset_m: [1.0, 1.6],
        }
    }
}

impl Default for StairsDesc {
    fn default() -> Self {
        StairsDesc {
            count: 0,
            steps: 5,
            step_height_m: 0.17,
            step_depth_m: 0.3,
            width_m: 2.0,
            offset_m: [1.5, 3.0],
        }
    }
}

impl Default for PathDesc {
    fn default() -> Self {
        PathDesc {
            radius_m: 16.0,
            radius_variation: 0.2,
            wiggle_m: 1.5,
            wiggle_wavelength_m: 12.0,
            speed_m_s: [0.3, 0.8],
            speed_wavelength_m: 15.0,
        }
    }
}

impl Default for LightingDesc {
    fn default() -> Self {
        LightingDesc {
            sun_azimuth_deg: 35.0,
            sun_elevation_deg: 40.0,
            sun_irradiance: 2.6,
            sky_irradiance: 0.9,
            haze_distance_m: 400.0,
            cloud_cover: 0.3,
        }
    }
}
