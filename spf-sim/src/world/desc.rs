//! The TOML world description: every parameter of a world, with the built-in presets.
//!
//! A description is a pure recipe; [`crate::World::build`] turns it into the scene,
//! deterministically from `seed`. Missing fields take the values of [`WorldDesc::default`]
//! (the `meadow` numbers), so a user file can override only what it changes.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError, check_positive, check_range};

/// Names of the built-in presets, in `spf-sim/worlds/<name>.toml`.
pub const PRESETS: [&str; 4] = ["meadow", "hillside", "forest", "urban"];

/// A complete world description (TOML root).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldDesc {
    /// Name of the world (written into recordings).
    pub name: String,
    /// Seed of every random choice of the world (terrain, grass, obstacles, path).
    pub seed: u64,
    /// Extent along x and y, metres; the world spans `[-size/2, size/2]` around the origin.
    pub size_m: [f64; 2],
    /// Support surface.
    pub terrain: TerrainDesc,
    /// Materials of the support surface.
    pub ground: GroundDesc,
    /// Penetrable vegetation.
    pub vegetation: VegetationDesc,
    /// Rigid obstacles.
    pub obstacles: ObstaclesDesc,
    /// The robot's path.
    pub path: PathDesc,
    /// Sun and sky.
    pub lighting: LightingDesc,
}

/// Support surface: a bilinear height field over nodes sampled from fractal noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainDesc {
    /// Node spacing of the height field, metres.
    pub grid_m: f64,
    /// Plane tilt (dz/dx, dz/dy), m/m.
    pub tilt: [f64; 2],
    /// Amplitude of the rolling fractal relief, metres.
    pub amplitude_m: f64,
    /// Wavelength of its first octave, metres.
    pub wavelength_m: f64,
    /// Octaves of the rolling relief.
    pub octaves: u32,
    /// Amplitude ratio between octaves.
    pub persistence: f64,
    /// Frequency ratio between octaves.
    pub lacunarity: f64,
    /// Amplitude of ridged relief (crests and gullies), metres.
    pub ridge_amplitude_m: f64,
    /// Wavelength of the ridges, metres.
    pub ridge_wavelength_m: f64,
    /// Amplitude of small bumps (tussocks, ruts), metres.
    pub bump_amplitude_m: f64,
    /// Wavelength of the small bumps, metres.
    pub bump_wavelength_m: f64,
}

/// Materials of the support surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundDesc {
    /// Fraction of the ground covered by leaf litter (0..1).
    pub litter_cover: f64,
    /// Fraction of the ground that is gravel (0..1).
    pub gravel_cover: f64,
    /// Patch size of the material mix, metres.
    pub patch_wavelength_m: f64,
    /// Half width of a paved walkway centred on the robot path (0 = none), metres.
    pub pavement_half_width_m: f64,
}

/// Penetrable vegetation: grass as a random field of thin slanted blades, plus bushes. Its
/// fields live on the terrain's node grid.
///
/// The blades are opaque cylinders of radius `blade_radius_m`, `blade_density_per_m2 × density`
/// of them per m², each with a random height in `[0.5, 1] × canopy height`. A ray crossing such a
/// field meets blades as a Poisson process, so its free path is exponential with extinction
/// coefficient `σ = 2 · r · n · P(blade taller than z) · (cos β + lean · sin β)` (β: elevation
/// of the ray). The camera intersects the blades themselves; the LiDAR draws the free path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VegetationDesc {
    /// Canopy height range of grass, metres (the field maps noise into it).
    pub height_m: [f64; 2],
    /// Patch size of the canopy height, metres.
    pub height_wavelength_m: f64,
    /// Fraction of the area that is bare (gaps), 0..1.
    pub gap_cover: f64,
    /// Patch size of the gaps, metres.
    pub gap_wavelength_m: f64,
    /// Relative density range (multiplies `blade_density_per_m2`, the maximum), each in 0..1.
    pub density: [f64; 2],
    /// Patch size of the density variation, metres.
    pub density_wavelength_m: f64,
    /// Blades per m² at relative density 1.
    pub blade_density_per_m2: f64,
    /// Blade radius, metres.
    pub blade_radius_m: f64,
    /// Mean |tan| of the blade lean (0 = upright).
    pub blade_lean: f64,
    /// Fraction of dry (yellow-brown) grass, 0..1.
    pub dry_cover: f64,
    /// Bushes per 100 m².
    pub bushes_per_100m2: f64,
    /// Bush radius range, metres.
    pub bush_radius_m: [f64; 2],
    /// Bush height range, metres.
    pub bush_height_m: [f64; 2],
    /// Relative density of bushes (multiplies `blade_density_per_m2`), 0..1.
    pub bush_density: f64,
    /// Canopy heights over which grass comes into flower, metres: the share of blades with a
    /// seed head (a straw- to purple-brown panicle over the top `flower_head_length` of the
    /// blade) ramps from 0 at the first to `flower_share` at the second. Tall, unmown grass
    /// flowers, short or grazed grass stays leafy, so in a real meadow the colour of the canopy
    /// top tells its height; bushes do not flower. The standard pipeline with the flowers
    /// (efca2cf, seeds 0–1, against the truth) scored the networks as without them: first test
    /// world SPF 0.306 ± 0.014 m against 0.306 ± 0.004, only-rgb 0.343 against 0.342, only-lidar
    /// unchanged (its inputs are); pooled over the test worlds SPF 0.319 against 0.316 — the
    /// colour cue to the canopy's height does not by itself make the camera worth more to the
    /// range than the LiDAR returns.
    pub flower_height_m: [f64; 2],
    /// Largest share of flowering blades, 0..1.
    pub flower_share: f64,
    /// Length of a seed head as a fraction of its blade, 0..1.
    pub flower_head_length: f64,
}

/// Rigid (impenetrable) obstacles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstaclesDesc {
    /// Smallest distance between the robot path centre line and any rigid obstacle, metres.
    pub path_clearance_m: f64,
    /// Tree trunks.
    pub trees: TreesDesc,
    /// Rocks.
    pub rocks: RocksDesc,
    /// Fences along the path.
    pub fences: FencesDesc,
    /// Walls along the path.
    pub walls: WallsDesc,
    /// Kerbs along the path.
    pub kerbs: KerbsDesc,
    /// Flights of stairs beside the path.
    pub stairs: StairsDesc,
}

/// Tree trunks: vertical truncated cones, and a crown layer that casts shadows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TreesDesc {
    /// Trunks per 100 m².
    pub per_100m2: f64,
    /// Trunk radius range at the base, metres.
    pub radius_m: [f64; 2],
    /// Trunk height range, metres.
    pub height_m: [f64; 2],
    /// Top radius / base radius.
    pub taper: f64,
    /// Fraction of the sky covered by crowns (shadows), 0..1.
    pub crown_cover: f64,
    /// Height of the crown layer above the ground, metres.
    pub crown_height_m: f64,
    /// Size of crown gaps, metres.
    pub crown_wavelength_m: f64,
}

/// Rocks: half-buried ellipsoids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RocksDesc {
    /// Rocks per 100 m².
    pub per_100m2: f64,
    /// Horizontal radius range, metres.
    pub radius_m: [f64; 2],
    /// Vertical / horizontal radius ratio range.
    pub flatness: [f64; 2],
    /// Fraction of the vertical radius below the ground, 0..1.
    pub buried: f64,
}

/// Fences: posts with rails or a wire mesh, parallel to the path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FencesDesc {
    /// Number of fence runs.
    pub count: u32,
    /// Length range of a run, metres.
    pub length_m: [f64; 2],
    /// Lateral offset range from the path centre line, metres (side chosen at random).
    pub offset_m: [f64; 2],
    /// Post spacing, metres.
    pub post_spacing_m: f64,
    /// Post edge (square section), metres.
    pub post_width_m: f64,
    /// Fence height, metres.
    pub height_m: f64,
    /// Horizontal rails per run (ignored with a mesh).
    pub rails: u32,
    /// Rail thickness, metres.
    pub rail_thickness_m: f64,
    /// Fraction of runs with a wire mesh instead of rails, 0..1.
    pub mesh_fraction: f64,
    /// Mesh cell, metres.
    pub mesh_cell_m: f64,
    /// Mesh wire thickness, metres.
    pub mesh_wire_m: f64,
}

/// Walls parallel to the path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WallsDesc {
    /// Number of walls.
    pub count: u32,
    /// Length range, metres.
    pub length_m: [f64; 2],
    /// Height range, metres.
    pub height_m: [f64; 2],
    /// Thickness, metres.
    pub thickness_m: f64,
    /// Lateral offset range from the path centre line, metres.
    pub offset_m: [f64; 2],
}

/// Kerbs: long low blocks parallel to the path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KerbsDesc {
    /// Number of kerb runs.
    pub count: u32,
    /// Length range of a run, metres.
    pub length_m: [f64; 2],
    /// Height above the ground, metres.
    pub height_m: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Lateral offset range from the path centre line, metres.
    pub offset_m: [f64; 2],
}

/// Flights of stairs beside the path (rising away from it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StairsDesc {
    /// Number of flights.
    pub count: u32,
    /// Steps per flight.
    pub steps: u32,
    /// Riser height, metres.
    pub step_height_m: f64,
    /// Tread depth, metres.
    pub step_depth_m: f64,
    /// Flight width, metres.
    pub width_m: f64,
    /// Lateral offset of the first step from the path centre line, metres.
    pub offset_m: [f64; 2],
}

/// The robot path: a smooth closed loop around the world centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathDesc {
    /// Mean loop radius, metres.
    pub radius_m: f64,
    /// Relative radius variation (2nd and 3rd harmonics), 0..0.5.
    pub radius_variation: f64,
    /// Amplitude of lateral wiggles, metres.
    pub wiggle_m: f64,
    /// Wavelength of the wiggles along the path, metres.
    pub wiggle_wavelength_m: f64,
    /// Walking speed range, m/s.
    pub speed_m_s: [f64; 2],
    /// Wavelength of the speed variation along the path, metres.
    pub speed_wavelength_m: f64,
}

/// Sun and sky (linear radiometric units; 1 ≈ a white surface at full exposure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LightingDesc {
    /// Sun azimuth from +x towards +y, degrees.
    pub sun_azimuth_deg: f64,
    /// Sun elevation above the horizon, degrees.
    pub sun_elevation_deg: f64,
    /// Direct sun irradiance (relative).
    pub sun_irradiance: f64,
    /// Diffuse sky irradiance (relative).
    pub sky_irradiance: f64,
    /// Distance at which haze reaches 63 %, metres.
    pub haze_distance_m: f64,
    /// Cloud cover of the sky dome (appearance only), 0..1.
    pub cloud_cover: f64,
}

fn check_pair(
    name: &'static str,
    v: [f64; 2],
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<()> {
    check_range(name, v[0], lo, hi, expected)?;
    check_range(name, v[1], v[0], hi, expected)
}

impl WorldDesc {
    /// The built-in preset called `name` (see [`PRESETS`]).
    ///
    /// # Errors
    /// [`SimError::UnknownPreset`] for another name; parse errors cannot happen for the shipped
    /// files (a test parses them all) but are reported as [`SimError::WorldParse`].
    pub fn preset(name: &str) -> Result<Self> {
        let text = match name {
            "meadow" => include_str!("../../worlds/meadow.toml"),
            "hillside" => include_str!("../../worlds/hillside.toml"),
            "forest" => include_str!("../../worlds/forest.toml"),
            "urban" => include_str!("../../worlds/urban.toml"),
            _ => {
                return Err(SimError::UnknownPreset {
                    name: name.to_owned(),
                    known: PRESETS.join(", "),
                });
            }
        };
        Self::from_toml(text, name)
    }

    /// Parse a description from TOML text; `origin` names it in errors.
    ///
    /// # Errors
    /// [`SimError::WorldParse`] for malformed TOML or unknown fields, and
    /// [`SimError::InvalidParameter`] for values out of range.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let desc: WorldDesc = toml::from_str(text).map_err(|e| SimError::WorldParse {
            name: origin.to_owned(),
            message: e.to_string(),
        })?;
        desc.validate()?;
        Ok(desc)
    }

    /// A preset name, or else a path to a TOML file.
    ///
    /// # Errors
    /// As [`WorldDesc::from_toml`], plus [`SimError::Io`] when the file cannot be read.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if PRESETS.contains(&name_or_path) {
            return Self::preset(name_or_path);
        }
        let path = std::path::Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, name_or_path)
    }

    /// Check every parameter's range.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        check_range("size_m", self.size_m[0], 20.0, 2000.0, "20..2000 m")?;
        check_range("size_m", self.size_m[1], 20.0, 2000.0, "20..2000 m")?;
        let t = &self.terrain;
        check_range("terrain.grid_m", t.grid_m, 0.01, 1.0, "0.01..1 m")?;
        check_range("terrain.tilt", t.tilt[0], -1.0, 1.0, "-1..1")?;
        check_range("terrain.tilt", t.tilt[1], -1.0, 1.0, "-1..1")?;
        check_range("terrain.amplitude_m", t.amplitude_m, 0.0, 100.0, "0..100 m")?;
        check_positive("terrain.wavelength_m", t.wavelength_m)?;
        check_range("terrain.octaves", f64::from(t.octaves), 1.0, 12.0, "1..12")?;
        check_range("terrain.persistence", t.persistence, 0.0, 1.0, "0..1")?;
        check_range("terrain.lacunarity", t.lacunarity, 1.0, 4.0, "1..4")?;
        check_range(
            "terrain.ridge_amplitude_m",
            t.ridge_amplitude_m,
            0.0,
            100.0,
            "0..100 m",
        )?;
        check_positive("terrain.ridge_wavelength_m", t.ridge_wavelength_m)?;
        check_range(
            "terrain.bump_amplitude_m",
            t.bump_amplitude_m,
            0.0,
            1.0,
            "0..1 m",
        )?;
        check_positive("terrain.bump_wavelength_m", t.bump_wavelength_m)?;
        let g = &self.ground;
        check_range("ground.litter_cover", g.litter_cover, 0.0, 1.0, "0..1")?;
        check_range("ground.gravel_cover", g.gravel_cover, 0.0, 1.0, "0..1")?;
        check_positive("ground.patch_wavelength_m", g.patch_wavelength_m)?;
        check_range(
            "ground.pavement_half_width_m",
            g.pavement_half_width_m,
            0.0,
            10.0,
            "0..10 m",
        )?;
        let v = &self.vegetation;
        check_pair(
            "vegetation.height_m",
            v.height_m,
            0.0,
            3.0,
            "ordered, 0..3 m",
        )?;
        check_positive("vegetation.height_wavelength_m", v.height_wavelength_m)?;
        check_range("vegetation.gap_cover", v.gap_cover, 0.0, 1.0, "0..1")?;
        check_positive("vegetation.gap_wavelength_m", v.gap_wavelength_m)?;
        check_pair("vegetation.density", v.density, 0.0, 1.0, "ordered, 0..1")?;
        check_positive("vegetation.density_wavelength_m", v.density_wavelength_m)?;
        check_range(
            "vegetation.blade_density_per_m2",
            v.blade_density_per_m2,
            0.0,
            1e5,
            "0..1e5",
        )?;
        check_range(
            "vegetation.blade_radius_m",
            v.blade_radius_m,
            1e-4,
            0.05,
            "1e-4..0.05 m",
        )?;
        check_range("vegetation.blade_lean", v.blade_lean, 0.0, 1.0, "0..1")?;
        // A blade (with its lean) must fit in its cell of edge 1/√n.
        if v.blade_density_per_m2 > 0.0 {
            let cell = 1.0 / v.blade_density_per_m2.sqrt();
            check_range(
                "vegetation.blade_radius_m",
                v.blade_radius_m,
                0.0,
                cell / 6.0,
                "< cell/6 = 1/(6√density) m",
            )?;
        }
        check_range("vegetation.dry_cover", v.dry_cover, 0.0, 1.0, "0..1")?;
        check_range(
            "vegetation.bushes_per_100m2",
            v.bushes_per_100m2,
            0.0,
            50.0,
            "0..50",
        )?;
        check_pair(
            "vegetation.bush_radius_m",
            v.bush_radius_m,
            0.05,
            5.0,
            "ordered, 0.05..5 m",
        )?;
        check_pair(
            "vegetation.bush_height_m",
            v.bush_height_m,
            0.05,
            3.0,
            "ordered, 0.05..3 m",
        )?;
        check_range("vegetation.bush_density", v.bush_density, 0.0, 1.0, "0..1")?;
        let fh = v.flower_height_m;
        let expected = "ordered 0..5 m, at least 1 mm apart";
        check_range("vegetation.flower_height_m", fh[0], 0.0, 5.0, expected)?;
        check_range(
            "vegetation.flower_height_m",
            fh[1],
            fh[0] + 1e-3,
            5.0,
            expected,
        )?;
        check_range("vegetation.flower_share", v.flower_share, 0.0, 1.0, "0..1")?;
        check_range(
            "vegetation.flower_head_length",
            v.flower_head_length,
            0.0,
            1.0,
            "0..1",
        )?;
        let o = &self.obstacles;
        check_range(
            "obstacles.path_clearance_m",
            o.path_clearance_m,
            0.3,
            10.0,
            "0.3..10 m",
        )?;
        let tr = &o.trees;
        check_range(
            "obstacles.trees.per_100m2",
            tr.per_100m2,
            0.0,
            50.0,
            "0..50",
        )?;
        check_pair(
            "obstacles.trees.radius_m",
            tr.radius_m,
            0.02,
            2.0,
            "ordered, 0.02..2 m",
        )?;
        check_pair(
            "obstacles.trees.height_m",
            tr.height_m,
            0.3,
            60.0,
            "ordered, 0.3..60 m",
        )?;
        check_range("obstacles.trees.taper", tr.taper, 0.0, 1.0, "0..1")?;
        check_range(
            "obstacles.trees.crown_cover",
            tr.crown_cover,
            0.0,
            1.0,
            "0..1",
        )?;
        check_positive("obstacles.trees.crown_height_m", tr.crown_height_m)?;
        check_positive("obstacles.trees.crown_wavelength_m", tr.crown_wavelength_m)?;
        let r = &o.rocks;
        check_range("obstacles.rocks.per_100m2", r.per_100m2, 0.0, 50.0, "0..50")?;
        check_pair(
            "obstacles.rocks.radius_m",
            r.radius_m,
            0.02,
            5.0,
            "ordered, 0.02..5 m",
        )?;
        check_pair(
            "obstacles.rocks.flatness",
            r.flatness,
            0.05,
            2.0,
            "ordered, 0.05..2",
        )?;
        check_range("obstacles.rocks.buried", r.buried, 0.0, 0.95, "0..0.95")?;
        let f = &o.fences;
        check_pair(
            "obstacles.fences.length_m",
            f.length_m,
            0.5,
            200.0,
            "ordered, 0.5..200 m",
        )?;
        check_pair(
            "obstacles.fences.offset_m",
            f.offset_m,
            0.0,
            50.0,
            "ordered, 0..50 m",
        )?;
        check_positive("obstacles.fences.post_spacing_m", f.post_spacing_m)?;
        check_range(
            "obstacles.fences.post_width_m",
            f.post_width_m,
            0.01,
            1.0,
            "0.01..1 m",
        )?;
        check_range(
            "obstacles.fences.height_m",
            f.height_m,
            0.1,
            5.0,
            "0.1..5 m",
        )?;
        check_range(
            "obstacles.fences.rail_thickness_m",
            f.rail_thickness_m,
            0.005,
            0.5,
            "0.005..0.5 m",
        )?;
        check_range(
            "obstacles.fences.mesh_fraction",
            f.mesh_fraction,
            0.0,
            1.0,
            "0..1",
        )?;
        check_range(
            "obstacles.fences.mesh_cell_m",
            f.mesh_cell_m,
            0.01,
            1.0,
            "0.01..1 m",
        )?;
        check_range(
            "obstacles.fences.mesh_wire_m",
            f.mesh_wire_m,
            0.001,
            f.mesh_cell_m,
            "0.001 m..mesh_cell_m",
        )?;
        let w = &o.walls;
        check_pair(
            "obstacles.walls.length_m",
            w.length_m,
            0.2,
            200.0,
            "ordered, 0.2..200 m",
        )?;
        check_pair(
            "obstacles.walls.height_m",
            w.height_m,
            0.05,
            10.0,
            "ordered, 0.05..10 m",
        )?;
        check_range(
            "obstacles.walls.thickness_m",
            w.thickness_m,
            0.02,
            3.0,
            "0.02..3 m",
        )?;
        check_pair(
            "obstacles.walls.offset_m",
            w.offset_m,
            0.0,
            50.0,
            "ordered, 0..50 m",
        )?;
        let k = &o.kerbs;
        check_pair(
            "obstacles.kerbs.length_m",
            k.length_m,
            0.2,
            200.0,
            "ordered, 0.2..200 m",
        )?;
        check_range(
            "obstacles.kerbs.height_m",
            k.height_m,
            0.01,
            1.0,
            "0.01..1 m",
        )?;
        check_range("obstacles.kerbs.width_m", k.width_m, 0.02, 2.0, "0.02..2 m")?;
        check_pair(
            "obstacles.kerbs.offset_m",
            k.offset_m,
            0.0,
            50.0,
            "ordered, 0..50 m",
        )?;
        let s = &o.stairs;
        check_range(
            "obstacles.stairs.steps",
            f64::from(s.steps),
            1.0,
            50.0,
            "1..50",
        )?;
        check_range(
            "obstacles.stairs.step_height_m",
            s.step_height_m,
            0.02,
            0.5,
            "0.02..0.5 m",
        )?;
        check_range(
            "obstacles.stairs.step_depth_m",
            s.step_depth_m,
            0.1,
            2.0,
            "0.1..2 m",
        )?;
        check_range(
            "obstacles.stairs.width_m",
            s.width_m,
            0.3,
            20.0,
            "0.3..20 m",
        )?;
        check_pair(
            "obstacles.stairs.offset_m",
            s.offset_m,
            0.0,
            50.0,
            "ordered, 0..50 m",
        )?;
        let p = &self.path;
        let half = 0.5 * self.size_m[0].min(self.size_m[1]);
        check_range(
            "path.radius_m",
            p.radius_m,
            2.0,
            half,
            "2 m..half the world size",
        )?;
        check_range(
            "path.radius_variation",
            p.radius_variation,
            0.0,
            0.5,
            "0..0.5",
        )?;
        check_range(
            "path.wiggle_m",
            p.wiggle_m,
            0.0,
            0.25 * p.radius_m,
            "0..radius/4 m",
        )?;
        check_positive("path.wiggle_wavelength_m", p.wiggle_wavelength_m)?;
        check_pair(
            "path.speed_m_s",
            p.speed_m_s,
            0.05,
            2.0,
            "ordered, 0.05..2 m/s",
        )?;
        check_positive("path.speed_wavelength_m", p.speed_wavelength_m)?;
        let l = &self.lighting;
        check_range(
            "lighting.sun_elevation_deg",
            l.sun_elevation_deg,
            1.0,
            90.0,
            "1..90°",
        )?;
        check_range(
            "lighting.sun_azimuth_deg",
            l.sun_azimuth_deg,
            -360.0,
            360.0,
            "-360..360°",
        )?;
        check_range(
            "lighting.sun_irradiance",
            l.sun_irradiance,
            0.0,
            100.0,
            "0..100",
        )?;
        check_range(
            "lighting.sky_irradiance",
            l.sky_irradiance,
            0.0,
            100.0,
            "0..100",
        )?;
        check_positive("lighting.haze_distance_m", l.haze_distance_m)?;
        check_range("lighting.cloud_cover", l.cloud_cover, 0.0, 1.0, "0..1")?;
        Ok(())
    }
}
