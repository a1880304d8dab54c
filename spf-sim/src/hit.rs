//! What a ray meets: class, material and geometry of a hit.

use nalgebra::Vector3;

/// Semantic class of a surface (the camera's ground-truth mask uses [`HitClass::mask_code`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HitClass {
    /// The support surface (terrain under the grass).
    Support,
    /// A rigid (impenetrable) obstacle.
    Rigid,
    /// Penetrable vegetation (grass, bushes); only sensor models produce it.
    Vegetation,
}

impl HitClass {
    /// Code of the ground-truth class mask: 0 rigid obstacle, 1 support surface; vegetation is
    /// never in the mask (it is see-through for the truth), sky/none is 255 ([`MASK_NONE`]).
    pub fn mask_code(self) -> u8 {
        match self {
            HitClass::Rigid => 0,
            HitClass::Support | HitClass::Vegetation => 1,
        }
    }

    /// Code of the LiDAR's per-point truth channel: 0 rigid, 1 support, 2 vegetation.
    pub fn point_code(self) -> u8 {
        match self {
            HitClass::Rigid => 0,
            HitClass::Support => 1,
            HitClass::Vegetation => 2,
        }
    }
}

/// Mask value for pixels whose ray meets nothing (sky).
pub const MASK_NONE: u8 = 255;

/// Surface materials (appearance and LiDAR reflectivity).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Material {
    /// Bare soil.
    Soil,
    /// Leaf litter on soil.
    Litter,
    /// Gravel.
    Gravel,
    /// Paving (asphalt, flagstones).
    Pavement,
    /// Grass blades.
    Grass,
    /// Bush leaves.
    Leaves,
    /// Tree bark.
    Bark,
    /// Rock.
    Rock,
    /// Sawn wood (fence posts, rails).
    Wood,
    /// Wire mesh.
    Metal,
    /// Concrete (walls, kerbs, stairs).
    Concrete,
}

impl Material {
    /// Diffuse reflectivity at the LiDAR's 905 nm, 0..1 (typical published values: vegetation is
    /// bright in the near infrared, soil and bark darker).
    pub fn nir_reflectivity(self) -> f64 {
        match self {
            Material::Soil => 0.25,
            Material::Litter => 0.35,
            Material::Gravel => 0.3,
            Material::Pavement => 0.18,
            Material::Grass => 0.5,
            Material::Leaves => 0.55,
            Material::Bark => 0.3,
            Material::Rock => 0.35,
            Material::Wood => 0.45,
            Material::Metal => 0.6,
            Material::Concrete => 0.4,
        }
    }
}

/// A ray's first hit on the opaque scene (support surface and rigid obstacles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray origin along the unit direction, metres.
    pub range_m: f64,
    /// Hit point, world frame (`odom`), metres.
    pub point: Vector3<f64>,
    /// Support or rigid.
    pub class: HitClass,
    /// Surface material.
    pub material: Material,
    /// Outward unit surface normal, world frame.
    pub normal: Vector3<f64>,
}
