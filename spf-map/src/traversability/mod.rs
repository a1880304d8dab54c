//! Traversability from a height layer: a geometric estimator (slope, step, roughness) and the
//! reference mapper's learned CNN (notes E7).

pub mod geometric;
pub mod learned;

pub use geometric::{
    GeometricTraversability, GeometricTraversabilityConfig, traversability_geometric,
};
pub use learned::{LearnedTraversability, dilation_fill};
