//! Rigid obstacle primitives and their exact ray intersections.

use nalgebra::Vector3;

use crate::Material;

/// Shape of a rigid obstacle (all in the world frame `odom`, metres).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Vertical truncated cone (tree trunk, round post): axis at (x, y), from `z0` up to `z1`.
    Cone {
        /// Axis position (x, y).
        xy: [f64; 2],
        /// Bottom height (buried below the ground).
        z0: f64,
        /// Top height.
        z1: f64,
        /// Radius at `z0`.
        r0: f64,
        /// Radius at `z1`.
        r1: f64,
    },
    /// Ellipsoid with a vertical semi-axis and yawed horizontal semi-axes (rocks).
    Ellipsoid {
        /// Centre.
        center: [f64; 3],
        /// Semi-axes along the local x, y and z.
        radii: [f64; 3],
        /// Yaw of the local x axis, rad.
        yaw: f64,
    },
    /// Yawed box (posts, rails, walls, kerbs, steps).
    Box {
        /// Centre.
        center: [f64; 3],
        /// Half extents along the local x, y and z.
        half: [f64; 3],
        /// Yaw of the local x axis, rad.
        yaw: f64,
    },
    /// Thin yawed box with a square wire pattern in its local x–z plane (fence mesh); rays through
    /// the holes pass.
    Mesh {
        /// Centre.
        center: [f64; 3],
        /// Half extents (local y is the thickness).
        half: [f64; 3],
        /// Yaw of the local x axis, rad.
        yaw: f64,
        /// Mesh cell, metres.
        cell_m: f64,
        /// Wire thickness, metres.
        wire_m: f64,
    },
}

/// A rigid obstacle: a shape and its surface material.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Geometry.
    pub shape: Shape,
    /// Surface material.
    pub material: Material,
}

#[inline]
fn to_local(center: [f64; 3], yaw: f64, p: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = yaw.sin_cos();
    let (dx, dy) = (p.x - center[0], p.y - center[1]);
    Vector3::new(c * dx + s * dy, -s * dx + c * dy, p.z - center[2])
}

#[inline]
fn dir_to_local(yaw: f64, d: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = yaw.sin_cos();
    Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
}

#[inline]
fn dir_to_world(yaw: f64, d: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = yaw.sin_cos();
    Vector3::new(c * d.x - s * d.y, s * d.x + c * d.y, d.z)
}

/// Slab test: entry and exit t and the entry face normal (local) of an axis-aligned box.
#[inline]
fn slab(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    half: [f64; 3],
) -> Option<(f64, f64, Vector3<f64>, Vector3<f64>)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut n0 = Vector3::zeros();
    let mut n1 = Vector3::zeros();
    for k in 0..3 {
        if d[k].abs() < 1e-300 {
            if o[k].abs() > half[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut a, mut b) = ((-half[k] - o[k]) * inv, (half[k] - o[k]) * inv);
        let mut sa = -1.0;
        if a > b {
            std::mem::swap(&mut a, &mut b);
            sa = 1.0;
        }
        if a > t0 {
            t0 = a;
            n0 = Vector3::zeros();
            n0[k] = sa;
        }
        if b < t1 {
            t1 = b;
            n1 = Vector3::zeros();
            n1[k] = -sa;
        }
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1, n0, n1))
}

impl Shape {
    /// First intersection with `t ∈ [t_min, t_max]`: ray parameter and outward unit normal.
    pub fn intersect(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        match *self {
            Shape::Cone { xy, z0, z1, r0, r1 } => cone_hit(xy, z0, z1, r0, r1, o, d, t_min, t_max),
            Shape::Ellipsoid { center, radii, yaw } => {
                let lo = to_local(center, yaw, o);
                let ld = dir_to_local(yaw, d);
                let so = Vector3::new(lo.x / radii[0], lo.y / radii[1], lo.z / radii[2]);
                let sd = Vector3::new(ld.x / radii[0], ld.y / radii[1], ld.z / radii[2]);
                let a = sd.dot(&sd);
                let b = so.dot(&sd);
                let c = so.dot(&so) - 1.0;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t = [(-b - sq) / a, (-b + sq) / a]
                    .into_iter()
                    .find(|&t| t >= t_min && t <= t_max)?;
                let p = so + sd * t;
                let nl = Vector3::new(p.x / radii[0], p.y / radii[1], p.z / radii[2]);
                Some((t, dir_to_world(yaw, &nl).normalize()))
            }
            Shape::Box { center, half, yaw } => {
                let lo = to_local(center, yaw, o);
                let ld = dir_to_local(yaw, d);
                let (t0, t1, n0, n1) = slab(&lo, &ld, half)?;
                if t0 >= t_min && t0 <= t_max {
                    Some((t0, dir_to_world(yaw, &n0)))
                } else if t0 < t_min && t1 >= t_min && t1 <= t_max {
                    // Inside the box: report the exit with the normal facing the ray origin.
                    Some((t_min, -dir_to_world(yaw, &n1)))
                } else {
                    None
                }
            }
            Shape::Mesh {
                center,
                half,
                yaw,
                cell_m,
                wire_m,
            } => {
                let lo = to_local(center, yaw, o);
                let ld = dir_to_local(yaw, d);
                let (t0, t1, n0, _) = slab(&lo, &ld, half)?;
                // Test the wire pattern at the panel's mid plane crossing (or the entry point for
                // rays along the panel).
                let tm = if ld.y.abs() > 1e-9 {
                    (-lo.y / ld.y).clamp(t0, t1)
                } else {
                    t0
                };
                if tm < t_min || tm > t_max {
                    return None;
                }
                let p = lo + ld * tm;
                let fu = (p.x + half[0]).rem_euclid(cell_m);
                let fv = (p.z + half[2]).rem_euclid(cell_m);
                let on_wire =
                    fu < wire_m || fv < wire_m || p.z > half[2] - wire_m || p.z < -half[2] + wire_m;
                on_wire.then(|| {
                    let n = if ld.y.abs() > 1e-9 {
                        Vector3::new(0.0, -ld.y.signum(), 0.0)
                    } else {
                        n0
                    };
                    (tm, dir_to_world(yaw, &n))
                })
            }
        }
    }

    /// Axis-aligned bounding box in the world: `[[x0, y0, z0], [x1, y1, z1]]`.
    pub fn aabb(&self) -> [[f64; 3]; 2] {
        match *self {
            Shape::Cone { xy, z0, z1, r0, r1 } => {
                let r = r0.max(r1);
                [[xy[0] - r, xy[1] - r, z0], [xy[0] + r, xy[1] + r, z1]]
            }
            Shape::Ellipsoid { center, radii, .. } => {
                let r = radii[0].max(radii[1]);
                [
                    [center[0] - r, center[1] - r, center[2] - radii[2]],
                    [center[0] + r, center[1] + r, center[2] + radii[2]],
                ]
            }
            Shape::Box { center, half, yaw }
            | Shape::Mesh {
                center, half, yaw, ..
            } => {
                let (s, c) = yaw.sin_cos();
                let ex = (c * half[0]).abs() + (s * half[1]).abs();
                let ey = (s * half[0]).abs() + (c * half[1]).abs();
                [
                    [center[0] - ex, center[1] - ey, center[2] - half[2]],
                    [center[0] + ex, center[1] + ey, center[2] + half[2]],
                ]
            }
        }
    }

    /// Top of the shape on the vertical line through (x, y), metres, or `None` if the line misses
    /// it. (Mesh holes are ignored: a fence panel counts as solid in height maps.)
    pub fn top_at(&self, x: f64, y: f64) -> Option<f64> {
        let o = Vector3::new(x, y, self.aabb()[1][2] + 1.0);
        let d = Vector3::new(0.0, 0.0, -1.0);
        match *self {
            Shape::Mesh {
                center, half, yaw, ..
            } => {
                let lo = to_local(center, yaw, &o);
                (lo.x.abs() <= half[0] && lo.y.abs() <= half[1]).then_some(center[2] + half[2])
            }
            _ => self
                .intersect(&o, &d, 0.0, f64::INFINITY)
                .map(|(t, _)| o.z - t),
        }
    }

    /// Smallest horizontal distance from (x, y) to the shape's footprint (0 inside), metres;
    /// conservative (the bounding circle for cones and ellipsoids, exact for boxes).
    pub fn footprint_distance(&self, x: f64, y: f64) -> f64 {
        match *self {
            Shape::Cone { xy, r0, r1, .. } => ((x - xy[0]).hypot(y - xy[1]) - r0.max(r1)).max(0.0),
            Shape::Ellipsoid { center, radii, .. } => {
                ((x - center[0]).hypot(y - center[1]) - radii[0].max(radii[1])).max(0.0)
            }
            Shape::Box { center, half, yaw }
            | Shape::Mesh {
                center, half, yaw, ..
            } => {
                let l = to_local(center, yaw, &Vector3::new(x, y, center[2]));
                let dx = (l.x.abs() - half[0]).max(0.0);
                let dy = (l.y.abs() - half[1]).max(0.0);
                dx.hypot(dy)
            }
        }
    }
}

fn cone_hit(
    xy: [f64; 2],
    z0: f64,
    z1: f64,
    r0: f64,
    r1: f64,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    t_min: f64,
    t_max: f64,
) -> Option<(f64, Vector3<f64>)> {
    // Lateral surface: (x − cx)² + (y − cy)² = (r0 + k (z − z0))², k = (r1 − r0)/(z1 − z0).
    let k = (r1 - r0) / (z1 - z0);
    let (px, py) = (o.x - xy[0], o.y - xy[1]);
    let rz = r0 + k * (o.z - z0);
    let a = d.x * d.x + d.y * d.y - k * k * d.z * d.z;
    let b = px * d.x + py * d.y - rz * k * d.z;
    let c = px * px + py * py - rz * rz;
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let disc = b * b - a * c;
    if disc >= 0.0 && a.abs() > 1e-300 {
        let sq = disc.sqrt();
        for t in [(-b - sq) / a, (-b + sq) / a] {
            if t < t_min || t > t_max || best.is_some_and(|(bt, _)| bt <= t) {
                continue;
            }
            let z = o.z + d.z * t;
            let r = r0 + k * (z - z0);
            if z < z0 || z > z1 || r < 0.0 {
                continue;
            }
            let (hx, hy) = (px + d.x * t, py + d.y * t);
            let n = Vector3::new(hx, hy, -k * r).normalize();
            best = Some((t, n));
        }
    }
    // Top cap.
    if d.z < 0.0 {
        let t = (z1 - o.z) / d.z;
        if t >= t_min && t <= t_max && best.is_none_or(|(bt, _)| t < bt) {
            let (hx, hy) = (px + d.x * t, py + d.y * t);
            if hx * hx + hy * hy <= r1 * r1 {
                best = Some((t, Vector3::new(0.0, 0.0, 1.0)));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_hits_lie_on_their_surfaces() {
        // Each hit point must satisfy the shape's implicit equation (exact up to rounding).
        let o = Vector3::new(-5.0, 0.1, 0.5);
        let d = Vector3::new(1.0, 0.0, 0.0);
        let cone = Shape::Cone {
            xy: [0.0, 0.0],
            z0: -0.5,
            z1: 5.0,
            r0: 0.4,
            r1: 0.2,
        };
        let (t, n) = cone.intersect(&o, &d, 0.0, 100.0).unwrap();
        let p = o + d * t;
        let r = 0.4 + (0.2 - 0.4) / 5.5 * (p.z + 0.5);
        assert!((p.x.hypot(p.y) - r).abs() < 1e-12);
        assert!(n.x < 0.0);
        let ell = Shape::Ellipsoid {
            center: [0.0, 0.0, 0.0],
            radii: [1.0, 0.5, 0.3],
            yaw: 0.7,
        };
        let oe = Vector3::new(-5.0, 0.1, 0.1);
        let (t, _) = ell.intersect(&oe, &d, 0.0, 100.0).unwrap();
        let p = oe + d * t;
        let l = to_local([0.0; 3], 0.7, &p);
        assert!(
            ((l.x / 1.0).powi(2) + (l.y / 0.5).powi(2) + (l.z / 0.3).powi(2) - 1.0).abs() < 1e-9
        );
        let bx = Shape::Box {
            center: [0.0, 0.0, 0.0],
            half: [0.5, 0.5, 1.0],
            yaw: std::f64::consts::FRAC_PI_4,
        };
        let (t, n) = bx.intersect(&o, &d, 0.0, 100.0).unwrap();
        // The rotated square's left corner is at x = −0.5·√2; at y = 0.1 the face is 0.1 further in.
        assert!((o.x + t - (-0.5 * 2f64.sqrt() + 0.1)).abs() < 1e-12, "{t}");
        assert!((n.norm() - 1.0).abs() < 1e-12 && n.x < 0.0);
        assert!(bx.top_at(0.0, 0.0).unwrap() == 1.0);
        assert!(bx.top_at(2.0, 0.0).is_none());
    }

    #[test]
    fn mesh_lets_rays_through_holes_and_stops_them_on_wires() {
        let mesh = Shape::Mesh {
            center: [0.0, 0.0, 1.0],
            half: [2.0, 0.005, 1.0],
            yaw: 0.0,
            cell_m: 0.1,
            wire_m: 0.01,
        };
        let d = Vector3::new(0.0, 1.0, 0.0);
        // x = 0.05 lies mid-cell (local u = 2.05, frac 0.05 > wire); z = 1.05 likewise.
        assert!(
            mesh.intersect(&Vector3::new(0.05, -3.0, 1.05), &d, 0.0, 10.0)
                .is_none()
        );
        // x = 0.005 lies on a vertical wire (frac of 2.005 by 0.1 = 0.005 < 0.01).
        assert!(
            mesh.intersect(&Vector3::new(0.005, -3.0, 1.05), &d, 0.0, 10.0)
                .is_some()
        );
    }
}
