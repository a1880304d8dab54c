//! A TF buffer: static and time-stamped transforms of a frame tree, looked up as
//! `target_from_source` at any time with interpolation (slerp for rotation, linear for
//! translation).

use std::collections::HashMap;

use nalgebra::Translation3;
use spf_types::{Isometry, Stamp, StampedTransform};

use crate::error::{IoError, Result};

/// Transforms of one parent→child edge.
#[derive(Debug, Clone, Default)]
struct Edge {
    parent: String,
    is_static: bool,
    /// (stamp, parent_from_child), sorted by stamp.
    samples: Vec<(Stamp, Isometry)>,
}

/// Static and dynamic transforms of one frame tree (or forest).
#[derive(Debug, Clone)]
pub struct TfBuffer {
    /// child frame → edge to its parent.
    edges: HashMap<String, Edge>,
    /// Allowed extrapolation beyond the first/last sample of a dynamic edge.
    tolerance: Stamp,
}

impl Default for TfBuffer {
    fn default() -> Self {
        TfBuffer::new(Stamp(0))
    }
}

fn interpolate(a: &(Stamp, Isometry), b: &(Stamp, Isometry), t: Stamp) -> Isometry {
    let span = (b.0.0 - a.0.0) as f64;
    let s = if span > 0.0 {
        ((t.0 - a.0.0) as f64 / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let ta = a.1.translation.vector;
    let tb = b.1.translation.vector;
    let rot =
        a.1.rotation
            .try_slerp(&b.1.rotation, s, 1e-9)
            .unwrap_or(if s < 0.5 { a.1.rotation } else { b.1.rotation });
    Isometry::from_parts(Translation3::from(ta + (tb - ta) * s), rot)
}

impl TfBuffer {
    /// An empty buffer that extrapolates dynamic transforms by at most `tolerance` beyond their
    /// buffered span (the nearest sample is used there).
    pub fn new(tolerance: Stamp) -> Self {
        TfBuffer {
            edges: HashMap::new(),
            tolerance,
        }
    }

    /// Add a transform (from `/tf` when `is_static` is false, `/tf_static` otherwise). A frame
    /// that gets a new parent is re-parented (as tf2 does); a static transform replaces the
    /// previous static one of its edge.
    pub fn insert(&mut self, t: &StampedTransform, is_static: bool) {
        let edge = self.edges.entry(t.child_frame.clone()).or_default();
        if edge.parent != t.parent_frame || edge.is_static != is_static {
            edge.parent = t.parent_frame.clone();
            edge.is_static = is_static;
            edge.samples.clear();
        }
        if is_static {
            edge.samples = vec![(t.stamp, t.parent_from_child)];
            return;
        }
        // Keep samples sorted (appending is the common case); a repeated stamp replaces.
        let i = edge.samples.partition_point(|s| s.0 < t.stamp);
        if edge.samples.get(i).is_some_and(|s| s.0 == t.stamp) {
            edge.samples[i].1 = t.parent_from_child;
        } else {
            edge.samples.insert(i, (t.stamp, t.parent_from_child));
        }
    }

    /// All frames known (children and parents).
    pub fn frames(&self) -> Vec<String> {
        let mut f: Vec<String> = self
            .edges
            .keys()
            .cloned()
            .chain(self.edges.values().map(|e| e.parent.clone()))
            .collect();
        f.sort();
        f.dedup();
        f
    }

    fn known(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|e| e.parent == frame)
    }

    /// The time span of the dynamic edge `parent → child`, if any.
    pub fn time_span(&self, child: &str) -> Option<(Stamp, Stamp)> {
        let e = self.edges.get(child)?;
        Some((e.samples.first()?.0, e.samples.last()?.0))
    }

    fn edge_at(&self, child: &str, e: &Edge, t: Stamp) -> Result<Isometry> {
        if e.is_static {
            return Ok(e.samples[0].1);
        }
        let (first, last) = (e.samples[0].0, e.samples[e.samples.len() - 1].0);
        if t < first || t > last {
            if t.0 < first.0 - self.tolerance.0 || t.0 > last.0 + self.tolerance.0 {
                return Err(IoError::Extrapolation {
                    parent: e.parent.clone(),
                    child: child.to_owned(),
                    stamp_ns: t.0,
                    first_ns: first.0,
                    last_ns: last.0,
                    tolerance_ns: self.tolerance.0,
                });
            }
            return Ok(if t < first {
                e.samples[0].1
            } else {
                e.samples[e.samples.len() - 1].1
            });
        }
        let i = e.samples.partition_point(|s| s.0 <= t);
        if i == 0 {
            return Ok(e.samples[0].1);
        }
        if i >= e.samples.len() {
            return Ok(e.samples[e.samples.len() - 1].1);
        }
        Ok(interpolate(&e.samples[i - 1], &e.samples[i], t))
    }

    /// Path from `frame` up to its root: the frames visited, root last.
    fn chain(&self, frame: &str) -> Vec<String> {
        let mut out = vec![frame.to_owned()];
        let mut cur = frame;
        while let Some(e) = self.edges.get(cur) {
            if out.contains(&e.parent) {
                break; // a cycle in bad data; stop rather than loop
            }
            out.push(e.parent.clone());
            cur = &e.parent;
        }
        out
    }

    /// `root_from_frame` composed along the chain up to (excluding) `stop`.
    fn up_to(&self, frame: &str, stop: &str, t: Stamp) -> Result<Isometry> {
        let mut acc = Isometry::identity();
        let mut cur = frame.to_owned();
        while cur != stop {
            let e = self.edges.get(&cur).expect("chain checked by caller");
            acc = self.edge_at(&cur, e, t)? * acc;
            cur = e.parent.clone();
        }
        Ok(acc)
    }

    /// The transform `target_from_source` at time `t`: maps points in `source` to `target`.
    pub fn lookup(&self, target: &str, source: &str, t: Stamp) -> Result<Isometry> {
        for f in [target, source] {
            if !self.known(f) {
                return Err(IoError::UnknownFrame {
                    frame: f.to_owned(),
                    known: self.frames().join(", "),
                });
            }
        }
        if target == source {
            return Ok(Isometry::identity());
        }
        let ct = self.chain(target);
        let cs = self.chain(source);
        let Some(common) = cs.iter().find(|f| ct.contains(f)).cloned() else {
            return Err(IoError::Disconnected {
                target: target.to_owned(),
                source_frame: source.to_owned(),
                target_root: ct.last().cloned().unwrap_or_default(),
                source_root: cs.last().cloned().unwrap_or_default(),
            });
        };
        let common_from_source = self.up_to(source, &common, t)?;
        let common_from_target = self.up_to(target, &common, t)?;
        Ok(common_from_target.inverse() * common_from_source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn tf(parent: &str, child: &str, t: i64, x: f64, yaw: f64) -> StampedTransform {
        StampedTransform {
            stamp: Stamp(t),
            parent_frame: parent.into(),
            child_frame: child.into(),
            parent_from_child: Isometry::from_parts(
                Translation3::new(x, 0.0, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            ),
        }
    }

    fn buffer() -> TfBuffer {
        let mut b = TfBuffer::new(Stamp(10));
        b.insert(&tf("odom", "base", 0, 0.0, 0.0), false);
        b.insert(
            &tf("odom", "base", 100, 2.0, std::f64::consts::FRAC_PI_2),
            false,
        );
        b.insert(&tf("base", "camera", 0, 0.5, 0.0), true);
        b.insert(&tf("base", "lidar", 0, -0.2, 0.0), true);
        b.insert(&tf("map", "other", 0, 1.0, 0.0), true);
        b
    }

    #[test]
    fn interpolates_translation_linearly_and_rotation_by_slerp() {
        let b = buffer();
        let odom_from_base = b.lookup("odom", "base", Stamp(50)).unwrap();
        assert!((odom_from_base.translation.vector - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(
            (odom_from_base.rotation.euler_angles().2 - std::f64::consts::FRAC_PI_4).abs() < 1e-12
        );
    }

    #[test]
    fn composes_through_the_common_ancestor() {
        let b = buffer();
        // camera and lidar are siblings under base: lidar_from_camera = (base_from_lidar)⁻¹ base_from_camera.
        let lidar_from_camera = b.lookup("lidar", "camera", Stamp(30)).unwrap();
        assert!(
            (lidar_from_camera.translation.vector - Vector3::new(0.7, 0.0, 0.0)).norm() < 1e-12
        );
        // odom_from_camera at t=100: base at x=2 yawed 90°, camera 0.5 ahead → (2, 0.5).
        let p = b.lookup("odom", "camera", Stamp(100)).unwrap() * nalgebra::Point3::origin();
        assert!((p.coords - Vector3::new(2.0, 0.5, 0.0)).norm() < 1e-12);
        // Inverse consistency.
        let a = b.lookup("camera", "odom", Stamp(70)).unwrap()
            * b.lookup("odom", "camera", Stamp(70)).unwrap();
        assert!(a.translation.vector.norm() < 1e-12 && a.rotation.angle() < 1e-12);
    }

    #[test]
    fn typed_errors_for_unknown_disconnected_and_extrapolation() {
        let b = buffer();
        assert!(matches!(
            b.lookup("odom", "nope", Stamp(0)),
            Err(IoError::UnknownFrame { .. })
        ));
        assert!(matches!(
            b.lookup("odom", "other", Stamp(0)),
            Err(IoError::Disconnected { .. })
        ));
        assert!(b.lookup("odom", "base", Stamp(105)).is_ok()); // within tolerance 10
        assert!(matches!(
            b.lookup("odom", "base", Stamp(111)),
            Err(IoError::Extrapolation { .. })
        ));
        assert!(matches!(
            b.lookup("odom", "camera", Stamp(-11)),
            Err(IoError::Extrapolation { .. })
        ));
    }
}
