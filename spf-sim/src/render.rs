//! Camera image formation: one ray per pixel against the opaque scene and the grass blades, sun
//! and sky lighting with shadows, haze, exposure, vignetting, noise and sRGB encoding; plus the
//! per-pixel ground truth.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use spf_types::float::{f64_to_index, index_to_f64, max as fmax};
use spf_types::{ImageF32, ImageU8, Isometry, Stamp};

use crate::camera::{CameraConfig, FisheyeCamera};
use crate::hit::{HitClass, MASK_NONE};
use crate::noise::value_fbm2;
use crate::rng::{Rng, hash2, mix64, normal_from_u64};
use crate::texture::{Flowering, grass_albedo, surface_albedo};
use crate::world::{
    BladeRay, BladeScratch, CastOrigin, NEAR_OBSTACLES_M, RawHit, VegetationHit, World,
};

/// One rendered camera frame with its ground truth.
///
/// - `rgb`: 8-bit sRGB, 3 channels (R, G, B), row-major.
/// - `gt_range_m`: per pixel, the Euclidean range (m) from the camera centre along the pixel ray
///   to the first support-surface or rigid-obstacle hit, IGNORING vegetation; **NaN** where the
///   ray meets nothing within `max_range_m` (sky).
/// - `gt_class`: per pixel, **0** rigid obstacle, **1** support surface, **255** sky/none.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Rendered image.
    pub rgb: ImageU8,
    /// True range to the support surface or rigid obstacle (NaN: none), metres.
    pub gt_range_m: ImageF32,
    /// True class: 0 rigid, 1 support, 255 none.
    pub gt_class: ImageU8,
}

type Rgb = [f64; 3];

/// Everything the per-pixel shader needs.
pub(crate) struct RenderJob<'a> {
    pub world: &'a World,
    pub cfg: &'a CameraConfig,
    pub camera: &'a FisheyeCamera,
    pub rays: &'a [[f32; 3]],
    pub odom_from_camera: Isometry,
    pub seed: u64,
    pub t_s: f64,
    pub stamp: Stamp,
}

fn sky(world: &World, d: &Vector3<f64>) -> Rgb {
    let l = world.sun_direction();
    let e = d.z.clamp(-1.0, 1.0);
    let up = e.max(0.0);
    let zenith = [0.22, 0.4, 0.8];
    let horizon = [0.7, 0.78, 0.9];
    let k = (1.0 - up).powi(4);
    let mut c = [
        1.3 * (zenith[0] + k * (horizon[0] - zenith[0])),
        1.3 * (zenith[1] + k * (horizon[1] - zenith[1])),
        1.3 * (zenith[2] + k * (horizon[2] - zenith[2])),
    ];
    let cd = d.dot(&l).max(0.0);
    let glow = 0.5 * cd.powi(8) + 25.0 * cd.powi(600);
    for v in &mut c {
        *v += glow;
    }
    let cover = world.desc().lighting.cloud_cover;
    if cover > 0.0 && e > 0.02 {
        let (px, py) = (d.x / e, d.y / e);
        let n = value_fbm2(world.desc().seed ^ 0xc10d, px * 1.3, py * 1.3);
        let a = ((n - (1.0 - cover)) / 0.15).clamp(0.0, 1.0) * (e * 8.0).min(1.0);
        let w = 1.5 + 0.4 * n;
        for v in &mut c {
            *v += a * (w - *v);
        }
    }
    c
}

/// A function of `x ≥ 0` tabulated at `steps + 1` equally spaced points over `[0, x_max]`
/// (as f32) and interpolated linearly; `None` beyond `x_max` (below 0, the value at 0).
struct LinearTable {
    values: Vec<f32>,
    per_unit: f64,
}

impl LinearTable {
    fn new(x_max: f64, steps: usize, f: impl Fn(f64) -> f64) -> Self {
        LinearTable {
            values: (0..=steps)
                .map(|k| f(k as f64 * x_max / steps as f64) as f32)
                .collect(),
            per_unit: steps as f64 / x_max,
        }
    }

    #[inline]
    fn at(&self, x: f64) -> Option<f64> {
        // (NaN-free max with 0 first: a NaN lands on 0.)
        let g = fmax(0.0, x) * self.per_unit;
        // Through u32 (a clamp and one conversion instruction; tables are far shorter). The
        // cell's two values in one checked look-up, which also ends the table: `g` at or beyond
        // the last value (the conversion saturates) leaves no pair.
        let k = f64_to_index(g);
        let pair = self.values.get(k..k + 2)?;
        let (a, b) = (f64::from(pair[0]), f64::from(pair[1]));
        Some(a + (g - index_to_f64(k)) * (b - a))
    }
}

/// Exposed radiance `x` → 8-bit sRGB level before noise: the soft-shoulder curve
/// `1 − e^(−x)`, then sRGB encoding, times 255. Tabulated over `[0, X_MAX]` and interpolated
/// linearly (the `exp` and `powf` were a tenth of a frame's time).
struct ToneCurve {
    dn: LinearTable,
}

impl ToneCurve {
    /// Table end: above it the level is within 0.01 of 255.
    const X_MAX: f64 = 16.0;
    /// Table steps. Interpolation error ≤ h² max|f''| / 8 ≈ 0.1 DN at the sRGB knee
    /// (lin ≈ 0.003), ≤ 0.01 DN above x = 0.05 — below the 1.5 DN read noise.
    const STEPS: usize = 16_384;

    fn exact(x: f64) -> f64 {
        let lin = 1.0 - (-x.max(0.0)).exp();
        let srgb = if lin <= 0.003_130_8 {
            12.92 * lin
        } else {
            1.055 * lin.powf(1.0 / 2.4) - 0.055
        };
        255.0 * srgb.clamp(0.0, 1.0)
    }

    fn get() -> &'static ToneCurve {
        static TONE: std::sync::OnceLock<ToneCurve> = std::sync::OnceLock::new();
        TONE.get_or_init(|| ToneCurve {
            dn: LinearTable::new(Self::X_MAX, Self::STEPS, Self::exact),
        })
    }

    #[inline]
    fn dn(&self, x: f64) -> f64 {
        self.dn.at(x).unwrap_or_else(|| Self::exact(x))
    }
}

/// `e^(−x)` for `x ≥ 0` (transmittances and haze), tabulated over `[0, X_MAX]` and
/// interpolated linearly: three per pixel through libm's `exp` were 2.7 % of a frame's
/// instructions.
struct NegExp {
    table: LinearTable,
}

impl NegExp {
    /// Table end: beyond it `e^(−x) < 1.3·10⁻¹⁴`, returned as 0.
    const X_MAX: f64 = 32.0;
    /// Table steps. Interpolation error ≤ h² max|f''| / 8 = (32 / 32768)² / 8 ≈ 1.2·10⁻⁷,
    /// plus ≤ 6·10⁻⁸ from the f32 table (absolute; the radiance it scales is quantised to
    /// 1 / 255 of its range).
    const STEPS: usize = 32_768;

    fn get() -> &'static NegExp {
        static TABLE: std::sync::OnceLock<NegExp> = std::sync::OnceLock::new();
        TABLE.get_or_init(|| NegExp {
            table: LinearTable::new(Self::X_MAX, Self::STEPS, |x| (-x).exp()),
        })
    }

    #[inline]
    fn at(&self, x: f64) -> f64 {
        self.table.at(x).unwrap_or(0.0)
    }
}

/// Image tiles whose rays search their grass blades together ([`Vegetation::blade_hits`]).
/// 16: 1.1 % fewer instructions per meadow frame than 8 (callgrind, 12 frames over a 60 s
/// walk; 12 px was no better), the same bytes (each ray gets its first blade whatever the
/// bundle).
const TILE: usize = 16;

/// Scratch of the tile-wise blade search, reused over a band's tiles.
#[derive(Default)]
struct TileScratch {
    blades: BladeScratch,
    /// The tile's rays in the canopy, and their pixels in the tile (increasing).
    bundle: Vec<BladeRay>,
    index: Vec<usize>,
    /// The first blade of each ray of `bundle`.
    hits: Vec<Option<VegetationHit>>,
}

/// Buffers of one band of rows, reused over the bands a rayon job renders.
#[derive(Default)]
struct BandScratch {
    radiance: Vec<Rgb>,
    /// One row's channel levels (DN) before noise.
    levels: Vec<f64>,
    casts: Vec<PixelCast>,
    tile: Vec<usize>,
    tile_scratch: TileScratch,
}

/// A pixel's casts against the opaque scene and the canopy (before its blades are known);
/// kept small, for a tile's casts stay in the first-level cache until they are shaded.
struct PixelCast {
    /// The cosine of the pixel ray's angle from the optical axis (vignetting), and the ray in
    /// the world frame.
    cos_axis: f64,
    d: Vector3<f64>,
    /// The opaque hit, its material and normal not yet looked up (most pixels show grass).
    hit: Option<RawHit>,
    /// Where the ray enters the canopy.
    entry: Option<f64>,
    rng_seed: u64,
}

impl RenderJob<'_> {
    /// `odom_from_camera_rot`: the pose's rotation as a matrix (a matrix–vector product is
    /// half a quaternion rotation's instructions).
    fn cast_pixel(
        &self,
        from: &CastOrigin,
        odom_from_camera_rot: &Matrix3<f64>,
        idx: usize,
    ) -> PixelCast {
        let w = self.world;
        let r = self.rays[idx];
        let ray_camera = Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
        let d = odom_from_camera_rot * ray_camera;
        let (hit, entry) = w.cast_with_canopy_from_raw(from, &d, self.cfg.max_range_m);
        PixelCast {
            cos_axis: ray_camera.z,
            d,
            hit,
            entry,
            rng_seed: hash2(self.seed, idx as i64, 0x9e1),
        }
    }

    /// The stretch of the pixel's ray searched for blades (`t_min ≥ t_max`: none), when it
    /// enters the canopy.
    fn blade_ray(&self, c: &PixelCast) -> Option<BladeRay> {
        let t_opaque = c.hit.map_or(self.cfg.max_range_m, |h| h.range_m());
        c.entry.map(|entry| BladeRay {
            d: c.d,
            t_min: entry.max(self.cfg.vegetation_near_clip_m),
            t_max: t_opaque.min(self.blade_far()),
            pixel_seed: c.rng_seed,
        })
    }

    /// End of the exact blade range (beyond it, the blades' free path), metres.
    fn blade_far(&self) -> f64 {
        self.cfg.blade_range_m.max(self.cfg.vegetation_near_clip_m)
    }

    /// The first blades of the pixels of one tile (`casts`, in the tile's row-major order),
    /// searched together: `s.hits[m]` answers `casts[s.index[m]]`, the pixels in the canopy.
    fn tile_blades(&self, casts: &[PixelCast], s: &mut TileScratch) {
        let w = self.world;
        let o = self.odom_from_camera.translation.vector;
        let footprint = 1.0 / self.camera.fx;
        s.bundle.clear();
        s.index.clear();
        s.hits.clear();
        for (k, c) in casts.iter().enumerate() {
            if let Some(b) = self.blade_ray(c) {
                s.bundle.push(b);
                s.index.push(k);
            }
        }
        if !s.bundle.is_empty() {
            s.hits.resize(s.bundle.len(), None);
            w.vegetation().blade_hits(
                w.terrain(),
                &o,
                &s.bundle,
                footprint,
                &mut s.hits,
                &mut s.blades,
            );
        }
    }

    fn shade_pixel(&self, px: &PixelCast, blade: Option<VegetationHit>) -> (Rgb, f32, u8) {
        let w = self.world;
        let o = self.odom_from_camera.translation.vector;
        let (d, hit) = (px.d, px.hit);
        let (gt_r, gt_c) = hit.map_or((f32::NAN, MASK_NONE), |h| {
            (h.range_m() as f32, h.class().mask_code())
        });
        let t_opaque = hit.map_or(self.cfg.max_range_m, |h| h.range_m());
        let blade_far = self.blade_far();
        let veg = px.entry.and_then(|entry| {
            let start = entry.max(self.cfg.vegetation_near_clip_m);
            blade.or_else(|| {
                // Beyond the blade range: the same blades' free path (memoryless, so it joins on).
                (t_opaque > blade_far).then(|| {
                    let tau = -(1.0 - crate::rng::unit_f64(mix64(px.rng_seed ^ 0x7a0))).ln();
                    w.vegetation().free_path_hit(
                        w.terrain(),
                        &o,
                        &d,
                        blade_far.max(start),
                        t_opaque,
                        tau,
                        self.cfg.free_path_step_m,
                        0.0,
                    )
                })?
            })
        });
        let light = &w.desc().lighting;
        let l = w.sun_direction();
        let sky_e = light.sky_irradiance * w.sky_openness();
        let v = &w.desc().vegetation;
        let sigma_unit = 2.0 * v.blade_radius_m * v.blade_density_per_m2;
        let neg_exp = NegExp::get();
        let (radiance, dist) = if let Some(vh) = veg {
            let p = o + d * vh.t;
            let s = vh.sample;
            let depth = (1.0 - vh.z_rel) * s.height_m;
            let lean = w.vegetation().lean();
            let (hx, hy) = (l.x - lean[0] * l.z, l.y - lean[1] * l.z);
            let horiz_l = (hx * hx + hy * hy).sqrt();
            let sig = sigma_unit * s.density;
            let t_sun = neg_exp.at(sig * 0.6 * horiz_l * depth / l.z.max(0.05));
            let ao = neg_exp.at(sig * 0.45 * depth);
            let vis = if t_sun > 0.02 {
                w.sun_visibility(&p)
            } else {
                0.0
            };
            let nb = if vh.normal.dot(&d) > 0.0 {
                -vh.normal
            } else {
                vh.normal
            };
            let facing = nb.dot(&l).abs();
            let flower = Flowering::at(v, s.height_m, s.bush);
            let alb = grass_albedo(vh.blade, vh.along_blade, s.dry, s.bush, vh.z_rel, flower);
            // Thin blades: diffuse on the lit side plus transmitted light (translucency).
            let sun = light.sun_irradiance * t_sun * vis * (0.25 + 0.75 * facing);
            let skyl = sky_e * ao * (0.55 + 0.45 * vh.along_blade);
            (
                [
                    alb[0] * (sun + skyl),
                    alb[1] * (sun * 1.05 + skyl),
                    alb[2] * (sun + skyl),
                ],
                vh.t,
            )
        } else if let Some(raw) = hit {
            let h = w.resolve(&o, &d, raw);
            let p = h.point;
            let n = if h.class == HitClass::Support {
                w.terrain().smooth_normal(p.x, p.y)
            } else {
                h.normal
            };
            let alb = surface_albedo(h.material, &p, w.desc().seed);
            let ndl = n.dot(&l).max(0.0);
            let (mut t_sun, mut ao) = (1.0, 1.0);
            if h.class == HitClass::Support {
                let s = w.vegetation_at(p.x, p.y);
                if s.height_m > 0.0 {
                    let sig = sigma_unit * s.density;
                    t_sun = neg_exp
                        .at(sig * 0.75 * s.height_m / l.z.max(0.05)
                            * (1.0 - l.z * l.z).sqrt().max(0.3));
                    ao = neg_exp.at(sig * 0.5 * s.height_m);
                }
            }
            let vis = if ndl > 0.0 && t_sun > 0.02 {
                w.sun_visibility(&(p + n * 1e-4))
            } else {
                0.0
            };
            let e =
                light.sun_irradiance * ndl * vis * t_sun + sky_e * ao * (0.5 + 0.5 * n.z.max(0.0));
            ([alb[0] * e, alb[1] * e, alb[2] * e], h.range_m)
        } else {
            (sky(w, &d), f64::INFINITY)
        };
        // Aerial perspective.
        let radiance = if dist.is_finite() {
            let k = 1.0 - neg_exp.at(dist / light.haze_distance_m);
            let hz = [0.75, 0.82, 0.95];
            [
                radiance[0] + k * (hz[0] - radiance[0]),
                radiance[1] + k * (hz[1] - radiance[1]),
                radiance[2] + k * (hz[2] - radiance[2]),
            ]
        } else {
            radiance
        };
        // Vignetting by the angle from the optical axis.
        let cos_t = px.cos_axis.clamp(0.0, 1.0);
        let vig = 1.0 - self.cfg.vignetting * (1.0 - cos_t * cos_t);
        (
            [radiance[0] * vig, radiance[1] * vig, radiance[2] * vig],
            gt_r,
            gt_c,
        )
    }

    /// Render the frame (rows in parallel; deterministic in `seed`).
    pub fn render(&self) -> CameraFrame {
        let (wd, ht) = (self.camera.width as usize, self.camera.height as usize);
        let mut rgb = vec![0u8; wd * ht * 3];
        let mut range = vec![f32::NAN; wd * ht];
        let mut class = vec![MASK_NONE; wd * ht];
        // Frame exposure: slow auto-exposure hunting plus a per-frame jitter.
        let mut frng = Rng::new(mix64(self.seed ^ 0xe790));
        let var = self.cfg.exposure_variation;
        let exposure = self.cfg.exposure
            * (1.0
                + var
                    * (0.6 * (self.t_s * 0.83).sin() + 0.4 * frng.normal().clamp(-2.0, 2.0) * 0.5));
        let (read, shot) = (self.cfg.read_noise_dn, self.cfg.shot_noise_dn);
        // Noise variance: read² + shot² · dn / 255.
        let (read_var, shot_var_per_dn) = (read * read, shot * shot / 255.0);
        let tone = ToneCurve::get();
        // Most pixels see the ground within a few metres: the obstacles near the camera, once.
        let from = self.world.cast_origin(
            self.odom_from_camera.translation.vector,
            NEAR_OBSTACLES_M,
            self.cfg.vegetation_near_clip_m,
        );
        let rot = self
            .odom_from_camera
            .rotation
            .to_rotation_matrix()
            .into_inner();
        // Bands of TILE rows, each tile by tile (its pixels' casts, then their blades together,
        // then their shading: a tile's casts stay in cache), then the sensor row by row.
        rgb.par_chunks_mut(wd * 3 * TILE)
            .zip(range.par_chunks_mut(wd * TILE))
            .zip(class.par_chunks_mut(wd * TILE))
            .enumerate()
            .for_each_init(
                BandScratch::default,
                |band_scratch, (band, ((rgb_band, range_band), class_band))| {
                    let first = band * TILE * wd;
                    let rows = range_band.len() / wd;
                    let BandScratch {
                        radiance,
                        levels,
                        casts,
                        tile,
                        tile_scratch: scratch,
                    } = band_scratch;
                    // Every pixel of the band is written below: no need to clear what is reused.
                    radiance.resize(range_band.len(), [0.0; 3]);
                    for col0 in (0..wd).step_by(TILE) {
                        let cols = col0..(col0 + TILE).min(wd);
                        tile.clear();
                        tile.extend(
                            (0..rows).flat_map(|row| cols.clone().map(move |c| row * wd + c)),
                        );
                        casts.clear();
                        casts.extend(
                            tile.iter()
                                .map(|&k| self.cast_pixel(&from, &rot, first + k)),
                        );
                        self.tile_blades(casts, scratch);
                        // The canopy pixels' blades, in the tile's order.
                        let mut blades = scratch.index.iter().zip(&scratch.hits).peekable();
                        for (m, (&k, px)) in tile.iter().zip(casts.iter()).enumerate() {
                            let blade = blades.next_if(|&(&at, _)| at == m).and_then(|(_, h)| *h);
                            let (rad, r, c) = self.shade_pixel(px, blade);
                            radiance[k] = rad;
                            range_band[k] = r;
                            class_band[k] = c;
                        }
                    }
                    for (in_band, (rgb_row, rad_row)) in rgb_band
                        .chunks_mut(wd * 3)
                        .zip(radiance.chunks(wd))
                        .enumerate()
                    {
                        let row = band * TILE + in_band;
                        // Soft shoulder tone curve, then sRGB encoding (a table look-up per
                        // channel), then sensor noise: the row's n-th channel value takes the
                        // stream's n-th draw, computed in place (vector lanes) rather than in turn.
                        levels.clear();
                        levels.extend(rad_row.iter().flatten().map(|&r| tone.dn(exposure * r)));
                        let rng = Rng::new(hash2(self.seed, row as i64, 0x7043));
                        for (k, (out, &dn)) in rgb_row.iter_mut().zip(levels.iter()).enumerate() {
                            let sd = (read_var + shot_var_per_dn * dn).sqrt();
                            let z = normal_from_u64(rng.peek_u64(k as u64));
                            *out = (dn + sd * z + 0.5).clamp(0.0, 255.0) as u8;
                        }
                    }
                },
            );
        let frame_id = self.cfg.frame_id.clone();
        let mk = |channels: u32| (self.camera.width, self.camera.height, channels);
        let (w, h, _) = mk(3);
        CameraFrame {
            rgb: spf_types::Image {
                stamp: self.stamp,
                frame_id: frame_id.clone(),
                width: w,
                height: h,
                channels: 3,
                data: rgb,
            },
            gt_range_m: spf_types::Image {
                stamp: self.stamp,
                frame_id: frame_id.clone(),
                width: w,
                height: h,
                channels: 1,
                data: range,
            },
            gt_class: spf_types::Image {
                stamp: self.stamp,
                frame_id,
                width: w,
                height: h,
                channels: 1,
                data: class,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{NegExp, ToneCurve};

    #[test]
    fn tabulated_negative_exponential_matches_libm_within_its_bound() {
        // Bound from NegExp's doc: h² max|f''| / 8 ≈ 1.2e-7 (f'' ≤ 1 on x ≥ 0) plus the f32
        // rounding of the table, ≤ 6e-8.
        let t = NegExp::get();
        let mut worst: f64 = 0.0;
        for k in 0..500_000 {
            let x = k as f64 * 40.0 / 500_000.0 + 3.7e-8;
            worst = worst.max((t.at(x) - (-x).exp()).abs());
        }
        assert!(worst < 1.9e-7, "worst {worst}");
        assert_eq!(t.at(0.0), 1.0);
        assert_eq!(t.at(-1.0), 1.0);
        assert_eq!(t.at(1e300), 0.0);
    }

    #[test]
    fn tabulated_tone_curve_matches_the_exact_one_below_the_read_noise() {
        // Bound from the table's doc: h² max|f''| / 8 with h = 16 / 16384 is ≈ 0.1 DN at the
        // sRGB knee; checked on a sweep that straddles every table cell edge.
        let tone = ToneCurve::get();
        let mut worst: f64 = 0.0;
        for k in 0..400_000 {
            let x = k as f64 * 20.0 / 400_000.0 + 1.3e-7;
            worst = worst.max((tone.dn(x) - ToneCurve::exact(x)).abs());
        }
        assert!(worst < 0.15, "worst {worst} DN");
        assert_eq!(tone.dn(-1.0), 0.0);
        assert!((tone.dn(50.0) - 255.0).abs() < 1e-9);
    }
}
