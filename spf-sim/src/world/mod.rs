//! The world: support surface, vegetation, rigid obstacles, the robot path and the sun.

/// The TOML world description and the built-in presets.
pub mod desc;
/// Bilinear height fields with exact ray intersection.
pub mod heightfield;
/// Rigid obstacle primitives.
pub mod obstacles;
/// The robot path.
pub mod path;
/// Vegetation fields, blades and free paths.
pub mod vegetation;

mod build;
mod desc_defaults;
mod obstacle_grid;

use nalgebra::Vector3;

pub use desc::{PRESETS, WorldDesc};
pub use heightfield::HeightField;
pub use obstacles::{Obstacle, Shape};
pub use path::{PathPose, RobotPath};
pub use vegetation::{BladeRay, BladeScratch, Vegetation, VegetationHit, VegetationSample};

use crate::hit::{Hit, HitClass, Material};
use crate::noise::{value_fbm2, value_noise2};

/// Crown density noise: crown-sized patches plus small sun flecks, in [0, 1).
pub(crate) fn crown_noise(seed: u64, wavelength_m: f64, x: f64, y: f64) -> f64 {
    0.75 * value_fbm2(seed ^ 0xc20e, x / wavelength_m, y / wavelength_m)
        + 0.25
            * value_noise2(
                seed ^ 0xc20f,
                5.0 * x / wavelength_m,
                5.0 * y / wavelength_m,
            )
}
use obstacle_grid::ObstacleGrid;

/// Radius around a sensor within which the obstacles are listed for its rays
/// ([`World::cast_origin`]; most of a camera frame's and a LiDAR scan's opaque hits are closer),
/// metres.
pub(crate) const NEAR_OBSTACLES_M: f64 = 4.0;

/// An opaque hit as a cast finds it ([`World::resolve`] adds its material and normal).
#[derive(Debug, Clone, Copy)]
pub(crate) enum RawHit {
    /// The support surface at ray parameter `t` (metres), with its gradient (dz/dx, dz/dy).
    Support { t: f64, gradient: [f64; 2] },
    /// Obstacle `obstacle` (an index of [`World::obstacles`]) at `t`, with its unit normal.
    Rigid {
        t: f64,
        obstacle: usize,
        normal: Vector3<f64>,
    },
}

impl RawHit {
    /// Range along the ray, metres.
    pub(crate) fn range_m(&self) -> f64 {
        match *self {
            RawHit::Support { t, .. } | RawHit::Rigid { t, .. } => t,
        }
    }

    /// Class of the surface hit.
    pub(crate) fn class(&self) -> HitClass {
        match self {
            RawHit::Support { .. } => HitClass::Support,
            RawHit::Rigid { .. } => HitClass::Rigid,
        }
    }
}

/// An origin prepared for many casts ([`World::cast_origin`]).
#[derive(Debug, Clone)]
pub struct CastOrigin {
    origin: Vector3<f64>,
    radius_m: f64,
    /// Ids of the obstacles whose bounding boxes may reach within `radius_m` of the origin.
    near: Vec<u32>,
    /// The canopy top's horizon from the origin (`None` for a single cast): rays above it
    /// meet neither the canopy nor the support surface, and skip their walk.
    horizon: Option<heightfield::Horizon>,
    /// The same for the rigid obstacles' bounding boxes.
    rigid_horizon: Option<heightfield::Horizon>,
    /// The square of the canopy horizon's lowest slope where that is negative, else +∞: a ray
    /// descending at least that steeply (`d_z² ≥ it · |d_xy|²`, `d_z < 0`) clears no sector,
    /// and skips the horizon test.
    steep_slope2: f64,
    /// Where the canopy and support walk of every ray starts, metres along the ray: the
    /// sensor's near clip when the support surface cannot be met before it, else 0.
    walk_start_m: f64,
}

impl CastOrigin {
    /// Where every ray's canopy and support walk starts, metres along the ray (the near clip
    /// given to [`World::cast_origin`] where the support surface cannot be met before it).
    pub fn walk_start_m(&self) -> f64 {
        self.walk_start_m
    }
}

/// A built world: everything a sensor or the robot needs to query, immutable and `Sync`.
#[derive(Debug, Clone)]
pub struct World {
    desc: WorldDesc,
    terrain: HeightField,
    vegetation: Vegetation,
    /// Support-surface material per terrain node (index of [`GROUND_MATERIALS`]).
    ground_material: Vec<u8>,
    obstacles: Vec<Obstacle>,
    grid: ObstacleGrid,
    path: RobotPath,
    /// Unit vector towards the sun, world frame.
    sun_dir: Vector3<f64>,
    /// Threshold of the crown noise above which the sun is blocked (∞ = no crowns).
    crown_threshold: f64,
    /// Highest obstacle top, metres.
    obstacle_top_m: f64,
    /// Obstacle-grid cells where an obstacle may cast a shadow.
    shadow_mask: Vec<bool>,
}

/// Materials the support surface can have, by their code in the material grid.
pub(crate) const GROUND_MATERIALS: [Material; 4] = [
    Material::Soil,
    Material::Litter,
    Material::Gravel,
    Material::Pavement,
];

impl World {
    /// Build the world described by `desc` (deterministic in `desc.seed`).
    ///
    /// # Errors
    /// [`crate::SimError::InvalidParameter`] for an invalid description and
    /// [`crate::SimError::PathDoesNotFit`] when the path leaves the world.
    pub fn build(desc: &WorldDesc) -> crate::Result<Self> {
        build::build(desc)
    }

    /// Build a built-in preset (see [`PRESETS`]).
    ///
    /// # Errors
    /// As [`WorldDesc::preset`] and [`World::build`].
    pub fn preset(name: &str) -> crate::Result<Self> {
        Self::build(&WorldDesc::preset(name)?)
    }

    /// The description this world was built from.
    pub fn desc(&self) -> &WorldDesc {
        &self.desc
    }

    /// Smallest and largest (x, y) of the world, metres.
    pub fn bounds(&self) -> [[f64; 2]; 2] {
        self.terrain.bounds()
    }

    /// Support-surface height at (x, y), metres (exact: the bilinear surface).
    pub fn support_height(&self, x: f64, y: f64) -> f64 {
        self.terrain.height(x, y)
    }

    /// Support-surface height and analytic gradient (dz/dx, dz/dy) at (x, y).
    pub fn support_height_gradient(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        self.terrain.height_gradient(x, y)
    }

    /// The support surface.
    pub fn terrain(&self) -> &HeightField {
        &self.terrain
    }

    /// The vegetation.
    pub fn vegetation(&self) -> &Vegetation {
        &self.vegetation
    }

    /// Vegetation state at (x, y).
    #[inline]
    pub fn vegetation_at(&self, x: f64, y: f64) -> VegetationSample {
        self.vegetation.sample(x, y)
    }

    /// The rigid obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The robot path.
    pub fn path(&self) -> &RobotPath {
        &self.path
    }

    /// Unit vector towards the sun, world frame.
    pub fn sun_direction(&self) -> Vector3<f64> {
        self.sun_dir
    }

    /// Material of the support surface at (x, y) (nearest node).
    pub fn ground_material(&self, x: f64, y: f64) -> Material {
        GROUND_MATERIALS[self.ground_material[self.terrain.nearest_node(x, y)] as usize]
    }

    /// Top of the rigid obstacles on the vertical line through (x, y), metres, if any.
    pub fn rigid_top(&self, x: f64, y: f64) -> Option<f64> {
        self.grid
            .ids_at(x, y)
            .iter()
            .filter_map(|&id| self.obstacles[id as usize].shape.top_at(x, y))
            .reduce(f64::max)
    }

    /// First hit of the ray `origin + t · dir` (`dir` unit) on the opaque scene — support surface
    /// and rigid obstacles, vegetation ignored — within `max_range_m`.
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max_range_m: f64) -> Option<Hit> {
        self.cast_with_canopy(origin, dir, max_range_m).0
    }

    /// [`World::cast`] plus where the ray first enters the vegetation canopy (if it does before
    /// `max_range_m`); the support surface is searched from there on, which saves the empty
    /// part of the ray.
    pub fn cast_with_canopy(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_range_m: f64,
    ) -> (Option<Hit>, Option<f64>) {
        let single = CastOrigin {
            origin: *origin,
            radius_m: 0.0,
            near: Vec::new(),
            horizon: None,
            rigid_horizon: None,
            steep_slope2: f64::INFINITY,
            walk_start_m: 0.0,
        };
        self.cast_with_canopy_from(&single, dir, max_range_m)
    }

    /// Many casts from one origin (a camera or a LiDAR at one instant): the rigid obstacles
    /// near it, within `radius_m`, are listed once, so that a ray whose opaque hit comes
    /// within that radius tests them directly instead of walking the obstacle grid; and the
    /// horizons of the canopy and of the obstacles around it are bounded once, so that rays
    /// rising above them (the sky of a camera frame, a dome LiDAR's upper beams) skip the
    /// height-field and obstacle-grid walks.
    ///
    /// `near_clip_m` is the sensor's vegetation near clip (its callers search the canopy from
    /// there on). When the support surface cannot be met before it (the origin is more than
    /// `near_clip_m` above the highest support node around it) the height-field walk of
    /// every ray starts there, which saves the cells next to the sensor: support and obstacle
    /// hits are those of a walk from 0 (to rounding), and a canopy entry before the clip is
    /// reported at the clip if the ray is in the canopy there, else at its next entry.
    pub fn cast_origin(&self, origin: Vector3<f64>, radius_m: f64, near_clip_m: f64) -> CastOrigin {
        let near_clip_m = near_clip_m.max(0.0);
        // Any point of a ray within `near_clip_m` lies within that distance of the origin
        // horizontally and no lower than `origin.z - near_clip_m`.
        let clear = near_clip_m > 0.0
            && origin.z - near_clip_m > self.terrain.max_around(origin.x, origin.y, near_clip_m);
        let horizon = heightfield::Horizon::new(self.vegetation.canopy_top(), &origin);
        let lowest = horizon.lowest_slope();
        CastOrigin {
            steep_slope2: if lowest < 0.0 {
                lowest * lowest
            } else {
                f64::INFINITY
            },
            walk_start_m: if clear { near_clip_m } else { 0.0 },
            origin,
            radius_m,
            near: if radius_m > 0.0 {
                self.grid.ids_near(origin.x, origin.y, radius_m)
            } else {
                Vec::new()
            },
            horizon: Some(horizon),
            rigid_horizon: Some({
                let mut h = heightfield::Horizon::empty(&origin);
                for ob in &self.obstacles {
                    let [lo, hi] = ob.shape.aabb();
                    h.cover([lo[0], lo[1]], [hi[0], hi[1]], hi[2]);
                }
                h
            }),
        }
    }

    /// [`World::cast_with_canopy`] from a prepared origin: the same opaque hits (to rounding),
    /// and the canopy entry from the origin's walk start on ([`World::cast_origin`]).
    #[inline]
    pub fn cast_with_canopy_from(
        &self,
        from: &CastOrigin,
        dir: &Vector3<f64>,
        max_range_m: f64,
    ) -> (Option<Hit>, Option<f64>) {
        let (raw, entry) = self.cast_with_canopy_from_raw(from, dir, max_range_m);
        (raw.map(|r| self.resolve(&from.origin, dir, r)), entry)
    }

    /// The opaque hit of a ray from `origin` along `dir` with its material and normal.
    #[inline]
    pub(crate) fn resolve(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, raw: RawHit) -> Hit {
        match raw {
            RawHit::Rigid {
                t,
                obstacle,
                normal,
            } => Hit {
                range_m: t,
                point: origin + dir * t,
                class: HitClass::Rigid,
                material: self.obstacles[obstacle].material,
                normal,
            },
            RawHit::Support { t, gradient } => {
                let point = origin + dir * t;
                Hit {
                    range_m: t,
                    point,
                    class: HitClass::Support,
                    material: self.ground_material(point.x, point.y),
                    normal: Vector3::new(-gradient[0], -gradient[1], 1.0).normalize(),
                }
            }
        }
    }

    /// [`World::cast_with_canopy_from`] with the opaque hit as found, before its material and
    /// normal are looked up ([`World::resolve`]): a camera pixel seen through grass needs
    /// neither.
    #[inline]
    pub(crate) fn cast_with_canopy_from_raw(
        &self,
        from: &CastOrigin,
        dir: &Vector3<f64>,
        max_range_m: f64,
    ) -> (Option<RawHit>, Option<f64>) {
        let origin = &from.origin;
        // The ray's sector and slope, needed by a horizon test (computed at most once).
        let mut ray = None;
        let mut horizon_ray = || *ray.get_or_insert_with(|| heightfield::HorizonRay::new(dir));
        let steep =
            dir.z < 0.0 && dir.z * dir.z >= from.steep_slope2 * (dir.x * dir.x + dir.y * dir.y);
        // The support surface lies under the canopy top: no entry, no support hit.
        let (entry, ground) = if !steep
            && from
                .horizon
                .as_ref()
                .is_some_and(|h| h.clears(&horizon_ray()))
        {
            (None, None)
        } else {
            self.vegetation.canopy_entry_and_support(
                &self.terrain,
                origin,
                dir,
                from.walk_start_m,
                max_range_m,
            )
        };
        (
            self.cast_from(from, dir, horizon_ray, ground, max_range_m),
            entry,
        )
    }

    #[inline]
    fn cast_from(
        &self,
        from: &CastOrigin,
        dir: &Vector3<f64>,
        mut horizon_ray: impl FnMut() -> heightfield::HorizonRay,
        ground: Option<heightfield::SurfaceHit>,
        max_range_m: f64,
    ) -> Option<RawHit> {
        let origin = &from.origin;
        let t_lim = ground.map_or(max_range_m, |g| g.t);
        // A hit before `t_lim < radius` lies within the radius, on an obstacle of the list.
        let near = t_lim < from.radius_m;
        // (Short-circuit: the horizon test only where the list does not settle it.)
        let rigid = if (near && from.near.is_empty())
            || from
                .rigid_horizon
                .as_ref()
                .is_some_and(|h| h.clears(&horizon_ray()))
        {
            None
        } else if near {
            from.near
                .iter()
                .filter_map(|&id| {
                    let (t, n) = self.obstacles[id as usize]
                        .shape
                        .intersect(origin, dir, 0.0, t_lim)?;
                    Some((id as usize, t, n))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
        } else {
            self.grid.cast(&self.obstacles, origin, dir, 0.0, t_lim)
        };
        if let Some((obstacle, t, normal)) = rigid {
            return Some(RawHit::Rigid {
                t,
                obstacle,
                normal,
            });
        }
        ground.map(|g| RawHit::Support {
            t: g.t,
            gradient: g.gradient,
        })
    }

    /// Sun visibility at `p` (0 shadow .. 1 lit): rigid obstacles cast hard shadows, the forest
    /// crown layer a dappled one. (The terrain does not shadow itself.)
    pub fn sun_visibility(&self, p: &Vector3<f64>) -> f64 {
        let l = self.sun_dir;
        let reach = ((self.obstacle_top_m - p.z) / l.z.max(1e-3)).max(0.0);
        let maybe_shadowed = self
            .grid
            .cell_index(p.x, p.y)
            .is_none_or(|c| self.shadow_mask[c]);
        if maybe_shadowed
            && reach > 0.0
            && self
                .grid
                .cast(&self.obstacles, &(p + l * 1e-4), &l, 0.0, reach)
                .is_some()
        {
            return 0.0;
        }
        self.crown_visibility(p)
    }

    /// Dappled light through the crown layer at `p`, 0..1 (1 without crowns).
    #[inline]
    pub fn crown_visibility(&self, p: &Vector3<f64>) -> f64 {
        // (The test inlined, the dappling out of line: most worlds have no crowns.)
        if !self.crown_threshold.is_finite() {
            return 1.0;
        }
        self.dappled(p)
    }

    fn dappled(&self, p: &Vector3<f64>) -> f64 {
        let tr = &self.desc.obstacles.trees;
        let l = self.sun_dir;
        let zc = self.terrain.height(p.x, p.y) + tr.crown_height_m;
        let s = ((zc - p.z) / l.z.max(1e-3)).max(0.0);
        let (qx, qy) = (p.x + l.x * s, p.y + l.y * s);
        let n = value_fbm2(
            self.desc.seed ^ 0xc20e,
            qx / tr.crown_wavelength_m,
            qy / tr.crown_wavelength_m,
        );
        let k = ((n - self.crown_threshold) / 0.04 + 0.5).clamp(0.0, 1.0);
        1.0 - 0.93 * k
    }

    /// Fraction of the sky not hidden by crowns (scales the diffuse light), 0..1.
    pub fn sky_openness(&self) -> f64 {
        if self.crown_threshold.is_finite() {
            1.0 - 0.6 * self.desc.obstacles.trees.crown_cover
        } else {
            1.0
        }
    }
}
