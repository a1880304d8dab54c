//! `spf eval`: the paper's Tables I and II (Sec. IV-C; reference notes C5) for trained models
//! on datasets, against the self-supervised labels and, where the dataset has it, against
//! ground truth; mean ± std over seeds; error-vs-distance box plots (Fig. 5).
//!
//! Pixel protocols (D = 5 m, V = 0.03 m² by default):
//! - **label**: `0 < label ≤ D`, label variance ≤ V and a LiDAR return `0 < x_d ≤ D` (paper);
//! - **gt**: the pixel's true class is *support surface*, `0 < true range ≤ D` and a LiDAR
//!   return `0 < x_d ≤ D`: how far each output is from the true support surface where the
//!   LiDAR saw something;
//! - **gt on label pixels**: the label protocol's pixels whose true class is support surface,
//!   `0 < true range ≤ D`, scored against ground truth: the paper's pixel set (where the
//!   robot's footholds reach) with the truth in place of the labels, so that a difference to
//!   the label protocol is the labels' own error and a difference to **gt** is what the model
//!   does outside the labelled region.
//!
//! Each protocol scores the raw LiDAR range x_d, the network's range channel, and the fused
//! output ŷ of paper eq. 3 (`spf_fuse::fuse`, hard mask, LiDAR-covered pixels) on the same
//! pixels, and ŷ with the free-space clamp (`FuseConfig::clamp_to_lidar`: a support pixel's
//! range is raised to the LiDAR return where it falls short of it; not in the paper). A
//! prediction the model did not make (non-finite, ≤ 0) counts as 0 m, never dropped.
//! mIoU: the hard mask against the segmentation labels (paper) and against the true classes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use spf_fuse::{FuseConfig, NetOutput, fuse};
use spf_net::Device;
use spf_net::checkpoint::{Weights, load_model};
use spf_net::data::{Frame, load_frames};
use spf_net::metrics::{MeanIou, RangeErrors};
use spf_types::{Image, ImageF32};

/// Evaluation settings.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Largest range counted, m (paper: 5).
    pub max_range_m: f32,
    /// Largest label variance counted, m² (paper: 0.03).
    pub max_variance_m2: f32,
    /// Fusion of the output (paper: hard mask, LiDAR pixels).
    pub fuse: FuseConfig,
    /// Which weights of each model folder.
    pub weights: Weights,
    /// Environments scored on their own but left out of `All` (the paper's All pools its
    /// three training environments; the urban Hönggerberg data is a domain-shift check).
    pub domain_shift: Vec<String>,
    /// Score as if the camera had failed: every frame's RGB input is black (0), as the
    /// training's RGB modality dropout blanks it (`TrainConfig::modality_dropout`), and the
    /// LiDAR input is kept. Not in the paper: how much of a fused model's accuracy comes from
    /// the camera on these data, and what the filter gives with a dead or covered lens.
    pub camera_failure: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            max_range_m: 5.0,
            max_variance_m2: 0.03,
            fuse: FuseConfig::default(),
            weights: Weights::Best,
            domain_shift: Vec::new(),
            camera_failure: false,
        }
    }
}

/// Raw / model / fused errors under one protocol.
#[derive(Debug, Clone, Default)]
pub struct Triple {
    /// Raw LiDAR.
    pub raw: RangeErrors,
    /// Range channel.
    pub model: RangeErrors,
    /// Fused output (eq. 3).
    pub fused: RangeErrors,
    /// Fused output with the free-space clamp (`FuseConfig::clamp_to_lidar`; not in the paper).
    pub fused_clamped: RangeErrors,
}

/// Accumulated errors of one model on one environment.
#[derive(Debug, Clone, Default)]
pub struct EnvErrors {
    /// Against the labels.
    pub label: Triple,
    /// Against ground truth (pixels: 0 when the data has none).
    pub gt: Triple,
    /// Against ground truth on the label protocol's pixels (pixels: 0 without ground truth).
    pub gt_label: Triple,
    /// Mask vs segmentation labels.
    pub miou: MeanIou,
    /// Mask vs true classes as the paper scores its hand labels: every pixel is support or not
    /// (rigid obstacles and pixels whose ray meets no surface, the sky, are both "not support").
    pub miou_gt: MeanIou,
    /// Mask vs true classes on the surfaces only: rigid vs support, the sky ignored.
    pub miou_gt_rigid: MeanIou,
    /// Frames evaluated.
    pub frames: usize,
}

fn image(f: &Frame, data: Vec<f32>) -> ImageF32 {
    Image {
        stamp: Default::default(),
        frame_id: "camera_optical".into(),
        width: f.size[1] as u32,
        height: f.size[0] as u32,
        channels: 1,
        data,
    }
}

/// Evaluate the model in `model_dir` on `datasets`, per environment.
pub fn evaluate_model(
    model_dir: &Path,
    datasets: &[PathBuf],
    cfg: &EvalConfig,
    device: &Device,
) -> anyhow::Result<BTreeMap<String, EnvErrors>> {
    let m = load_model(model_dir, cfg.weights, device)
        .with_context(|| format!("loading the model in {}", model_dir.display()))?;
    let frames = load_frames(datasets, m.config.model.image_size)?;
    if m.config.model.needs_geometry() {
        spf_net::data::check_geometry(&frames)?;
    }
    let mut out: BTreeMap<String, EnvErrors> = BTreeMap::new();
    let d = cfg.max_range_m;
    let clamped = FuseConfig {
        clamp_to_lidar: true,
        ..cfg.fuse.clone()
    };
    let mut black = Vec::new();
    for f in &frames {
        let cos = f
            .rays_camera
            .as_deref()
            .zip(f.down_camera)
            .map(|(rays, down)| spf_net::reference::ray_down_cosines(rays, down));
        let rgb = if cfg.camera_failure {
            black.resize(f.rgb.len(), 0.0);
            &black
        } else {
            &f.rgb
        };
        let p = m
            .net
            .predict_geo(rgb, &f.lidar_range_m, cos.as_deref(), f.size, device)?;
        let net_out = NetOutput {
            range_m: image(f, p.range_m.clone()),
            support_probability: image(f, p.support_probability.clone()),
            range_std_m: None,
        };
        let x_d = image(f, f.lidar_range_m.clone());
        let fused = fuse(&x_d, &net_out, &cfg.fuse)?;
        let fused_clamped = fuse(&x_d, &net_out, &clamped)?;
        let e = out.entry(f.environment.clone()).or_default();
        e.frames += 1;
        let lidar_ok: Vec<bool> = f.lidar_range_m.iter().map(|&x| x > 0.0 && x <= d).collect();
        let score = |t: &mut Triple, truth: &[f32], select: &[bool]| -> anyhow::Result<()> {
            t.raw.add_selected(truth, &f.lidar_range_m, select)?;
            t.model.add_selected(truth, &p.range_m, select)?;
            t.fused.add_selected(truth, &fused.range_m.data, select)?;
            t.fused_clamped
                .add_selected(truth, &fused_clamped.range_m.data, select)?;
            Ok(())
        };
        let on_label: Vec<bool> = (0..lidar_ok.len())
            .map(|i| {
                let (y, v) = (f.label_range_m[i], f.label_variance_m2[i]);
                lidar_ok[i] && y > 0.0 && y <= d && v <= cfg.max_variance_m2
            })
            .collect();
        score(&mut e.label, &f.label_range_m, &on_label)?;
        let mask: Vec<u8> = p
            .support_probability
            .iter()
            .map(|&q| (q > 0.5) as u8)
            .collect();
        if let Some(seg) = &f.seg_label {
            e.miou.add(&mask, seg)?;
        }
        if let (Some(gr), Some(gc)) = (&f.gt_range_m, &f.gt_class) {
            let sel: Vec<bool> = (0..lidar_ok.len())
                .map(|i| lidar_ok[i] && gc[i] == 1 && gr[i] > 0.0 && gr[i] <= d)
                .collect();
            score(&mut e.gt, gr, &sel)?;
            // The label pixels that are also ground-truth pixels.
            let label_truth: Vec<bool> = on_label.iter().zip(&sel).map(|(&l, &g)| l && g).collect();
            score(&mut e.gt_label, gr, &label_truth)?;
            let binary: Vec<u8> = gc.iter().map(|&c| u8::from(c == 1)).collect();
            e.miou_gt.add(&mask, &binary)?;
            e.miou_gt_rigid.add(&mask, gc)?;
        }
    }
    if out.is_empty() {
        bail!("the datasets hold no frames");
    }
    pool_all(&mut out, &cfg.domain_shift)?;
    Ok(out)
}

/// Add the `All` row: every environment's errors pooled, the `domain_shift` ones left out.
///
/// # Errors
/// When nothing is left to pool.
pub fn pool_all(
    out: &mut BTreeMap<String, EnvErrors>,
    domain_shift: &[String],
) -> anyhow::Result<()> {
    let mut all = EnvErrors::default();
    let mut pooled = 0;
    for (_, e) in out.iter().filter(|(env, _)| !domain_shift.contains(env)) {
        merge(&mut all, e);
        pooled += 1;
    }
    if pooled == 0 {
        bail!(
            "every environment of the datasets ({:?}) is a domain-shift one: All would be empty",
            out.keys().collect::<Vec<_>>()
        );
    }
    out.insert("All".into(), all);
    Ok(())
}

fn merge(into: &mut EnvErrors, e: &EnvErrors) {
    let m = |a: &mut Triple, b: &Triple| {
        a.raw.merge(&b.raw);
        a.model.merge(&b.model);
        a.fused.merge(&b.fused);
        a.fused_clamped.merge(&b.fused_clamped);
    };
    m(&mut into.label, &e.label);
    m(&mut into.gt, &e.gt);
    m(&mut into.gt_label, &e.gt_label);
    into.miou.merge(&e.miou);
    into.miou_gt.merge(&e.miou_gt);
    into.miou_gt_rigid.merge(&e.miou_gt_rigid);
    into.frames += e.frames;
}

/// RMSE and REL (mean over seeds, and their std when there are several seeds).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Metric {
    /// RMSE, m.
    pub rmse_m: Option<f64>,
    /// REL.
    pub rel: Option<f64>,
    /// Std of the RMSE over seeds, m.
    pub rmse_m_std: Option<f64>,
    /// Std of the REL over seeds.
    pub rel_std: Option<f64>,
    /// Pixels (of the first seed; the same for every seed).
    pub pixels: u64,
}

/// Raw / model / fused.
#[derive(Debug, Clone, Serialize, Default)]
pub struct TripleScores {
    /// Raw LiDAR.
    pub raw: Metric,
    /// Range channel.
    pub model: Metric,
    /// Fused output.
    pub fused: Metric,
    /// Fused output with the free-space clamp.
    pub fused_clamped: Metric,
}

/// One environment's table row.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Scores {
    /// Against the labels.
    pub label: TripleScores,
    /// Against ground truth, when the data has it.
    pub gt: Option<TripleScores>,
    /// Against ground truth on the label protocol's pixels, when the data has it.
    pub gt_label: Option<TripleScores>,
    /// mIoU vs segmentation labels, % (mean over seeds).
    pub miou: Option<f64>,
    /// Its std over seeds.
    pub miou_std: Option<f64>,
    /// mIoU vs true classes, %: support vs everything else (the paper's protocol).
    pub miou_gt: Option<f64>,
    /// mIoU vs true classes on the surfaces only (rigid vs support, the sky ignored), %.
    pub miou_gt_rigid: Option<f64>,
    /// Label-protocol pixels.
    pub pixels: u64,
    /// Frames.
    pub frames: usize,
}

fn mean_std(v: &[f64]) -> (Option<f64>, Option<f64>) {
    if v.is_empty() {
        return (None, None);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let s = (v.len() > 1)
        .then(|| (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt());
    (Some(m), s)
}

fn metric(seeds: &[&RangeErrors]) -> Metric {
    let r: Vec<f64> = seeds.iter().filter_map(|e| e.rmse_m()).collect();
    let l: Vec<f64> = seeds.iter().filter_map(|e| e.rel()).collect();
    let (rmse_m, rmse_m_std) = mean_std(&r);
    let (rel, rel_std) = mean_std(&l);
    Metric {
        rmse_m,
        rel,
        rmse_m_std,
        rel_std,
        pixels: seeds.first().map_or(0, |e| e.pixels()),
    }
}

fn triple(seeds: &[&Triple]) -> TripleScores {
    TripleScores {
        raw: metric(&seeds.iter().map(|t| &t.raw).collect::<Vec<_>>()),
        model: metric(&seeds.iter().map(|t| &t.model).collect::<Vec<_>>()),
        fused: metric(&seeds.iter().map(|t| &t.fused).collect::<Vec<_>>()),
        fused_clamped: metric(&seeds.iter().map(|t| &t.fused_clamped).collect::<Vec<_>>()),
    }
}

/// Scores per environment from the errors of each seed.
pub fn scores(per_seed: &[BTreeMap<String, EnvErrors>]) -> BTreeMap<String, Scores> {
    let mut out = BTreeMap::new();
    let Some(first) = per_seed.first() else {
        return out;
    };
    for env in first.keys() {
        let es: Vec<&EnvErrors> = per_seed.iter().filter_map(|m| m.get(env)).collect();
        let has_gt = es.iter().any(|e| e.gt.raw.pixels() > 0);
        let (miou, miou_std) = mean_std(
            &es.iter()
                .filter_map(|e| e.miou.miou_percent())
                .collect::<Vec<_>>(),
        );
        let (miou_gt, _) = mean_std(
            &es.iter()
                .filter_map(|e| e.miou_gt.miou_percent())
                .collect::<Vec<_>>(),
        );
        let (miou_gt_rigid, _) = mean_std(
            &es.iter()
                .filter_map(|e| e.miou_gt_rigid.miou_percent())
                .collect::<Vec<_>>(),
        );
        out.insert(
            env.clone(),
            Scores {
                label: triple(&es.iter().map(|e| &e.label).collect::<Vec<_>>()),
                gt: has_gt.then(|| triple(&es.iter().map(|e| &e.gt).collect::<Vec<_>>())),
                gt_label: has_gt
                    .then(|| triple(&es.iter().map(|e| &e.gt_label).collect::<Vec<_>>())),
                miou,
                miou_std,
                miou_gt,
                miou_gt_rigid,
                pixels: es[0].label.raw.pixels(),
                frames: es[0].frames,
            },
        );
    }
    out
}

/// The model folders of `dir`: `dir` itself (a one-seed `spf train` folder, with its
/// `config.json`), or its sub-folders holding a `config.json` (`seed_*` of a several-seed run),
/// in seed order. A folder holding both is an error naming it: which one was meant cannot be
/// told (a one-seed run written into an old several-seed folder, or the reverse), and picking
/// one would score a stale model without a word.
pub fn model_dirs(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("config.json").exists())
        .collect();
    // seed_2 before seed_10: by the number after the last `_`, then by name.
    let seed_of = |p: &PathBuf| {
        p.file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.rsplit('_').next())
            .and_then(|k| k.parse::<u64>().ok())
    };
    subs.sort_by(|a, b| seed_of(a).cmp(&seed_of(b)).then_with(|| a.cmp(b)));
    let own = dir.join("config.json").exists();
    match (own, subs.is_empty()) {
        (true, true) => Ok(vec![dir.to_owned()]),
        (false, false) => Ok(subs),
        (true, false) => bail!(
            "{} holds a model (config.json) and model folders ({}): train into an empty folder \
             (a one-seed run into an old several-seed folder, or the reverse, leaves both)",
            dir.display(),
            subs.iter()
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        (false, true) => bail!(
            "{} holds no model (no config.json, no seed_* folders)",
            dir.display()
        ),
    }
}

fn fmt(m: &Metric, f: impl Fn(&Metric) -> (Option<f64>, Option<f64>)) -> String {
    match f(m) {
        (Some(v), Some(s)) => format!("{v:.3} ± {s:.3}"),
        (Some(v), None) => format!("{v:.3}"),
        _ => "–".into(),
    }
}

/// Markdown tables like the paper's Tables I and II.
pub fn markdown(scores: &BTreeMap<String, Scores>, seeds: usize) -> String {
    let mut s = String::new();
    let table = |s: &mut String, title: &str, get: &dyn Fn(&Scores) -> Option<TripleScores>| {
        s.push_str(&format!(
            "\n### {title}\n\n| environment | pixels | raw RMSE (m) | raw REL | model RMSE (m) | model REL | fused RMSE (m) | fused REL | fused + free space RMSE (m) | fused + free space REL |\n|---|---|---|---|---|---|---|---|---|---|\n"
        ));
        for (env, sc) in scores {
            let Some(t) = get(sc) else { continue };
            s.push_str(&format!(
                "| {env} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                t.raw.pixels,
                fmt(&t.raw, |m| (m.rmse_m, m.rmse_m_std)),
                fmt(&t.raw, |m| (m.rel, m.rel_std)),
                fmt(&t.model, |m| (m.rmse_m, m.rmse_m_std)),
                fmt(&t.model, |m| (m.rel, m.rel_std)),
                fmt(&t.fused, |m| (m.rmse_m, m.rmse_m_std)),
                fmt(&t.fused, |m| (m.rel, m.rel_std)),
                fmt(&t.fused_clamped, |m| (m.rmse_m, m.rmse_m_std)),
                fmt(&t.fused_clamped, |m| (m.rel, m.rel_std)),
            ));
        }
    };
    s.push_str(&format!(
        "Support-surface range errors (paper Table I protocol; {seeds} seed(s), mean ± std).\n"
    ));
    table(&mut s, "Against the self-supervised labels", &|sc| {
        Some(sc.label.clone())
    });
    table(
        &mut s,
        "Against ground truth (true support surface)",
        &|sc| sc.gt.clone(),
    );
    table(
        &mut s,
        "Against ground truth on the label pixels (the paper's pixel set, true support surface)",
        &|sc| sc.gt_label.clone(),
    );
    s.push_str(
        "\n### Mask mIoU (paper Table II)\n\nSupport vs not support over every labelled pixel, \
         as the paper scores its hand labels; `surfaces only` scores rigid vs support on the \
         pixels whose ray meets a surface (the sky ignored).\n\n| environment | frames | mIoU \
         vs labels (%) | mIoU vs truth (%) | mIoU vs truth, surfaces only (%) |\n|---|---|---|---|---|\n",
    );
    for (env, sc) in scores {
        let m = match (sc.miou, sc.miou_std) {
            (Some(v), Some(s)) => format!("{v:.1} ± {s:.1}"),
            (Some(v), None) => format!("{v:.1}"),
            _ => "–".into(),
        };
        let g = sc.miou_gt.map_or("–".into(), |v| format!("{v:.1}"));
        let r = sc.miou_gt_rigid.map_or("–".into(), |v| format!("{v:.1}"));
        s.push_str(&format!("| {env} | {} | {m} | {g} | {r} |\n", sc.frames));
    }
    s
}

/// The JSON report: the `All` row at the top level (`label`, `gt`, `miou`, `pixels`), every
/// environment under `environments`.
pub fn json(scores: &BTreeMap<String, Scores>, models: &[PathBuf]) -> serde_json::Value {
    let all = scores.get("All").cloned().unwrap_or_default();
    let mut v = serde_json::to_value(&all).expect("scores serialise");
    v["environments"] = serde_json::to_value(scores).expect("scores serialise");
    v["models"] = serde_json::to_value(
        models
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>(),
    )
    .expect("paths");
    v
}

/// Box plots of |e| per 2 m label-range bin (paper Fig. 5): raw (grey), model (blue), fused
/// (green) side by side per bin; whiskers at the 5th/95th percentile, box at the quartiles,
/// black median; the y axis from 0 to the largest 95th percentile, its top value printed.
pub fn box_plot(path: &Path, e: &Triple) -> anyhow::Result<()> {
    use image::{Rgb, RgbImage};
    let (w, h) = (520u32, 260u32);
    let (x0, y0, y1) = (40u32, 20u32, 230u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let series = [
        (&e.raw, [150u8, 150, 150]),
        (&e.model, [60, 110, 200]),
        (&e.fused, [60, 170, 80]),
    ];
    let q = |v: &[f32], p: f64| -> f32 {
        let mut s = v.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        s[((s.len() - 1) as f64 * p).round() as usize]
    };
    let top = series
        .iter()
        .flat_map(|(s, _)| {
            s.abs_by_distance
                .iter()
                .filter(|b| !b.is_empty())
                .map(|b| q(b, 0.95))
        })
        .fold(0.05f32, f32::max);
    let ypix = |v: f32| y1 - (((v / top).clamp(0.0, 1.0)) * (y1 - y0) as f32) as u32;
    // Axes.
    for y in y0..=y1 {
        img.put_pixel(x0 - 2, y, Rgb([0, 0, 0]));
    }
    for x in x0 - 2..w - 10 {
        img.put_pixel(x, y1 + 1, Rgb([0, 0, 0]));
    }
    spf_map::draw_text(&mut img, 2, y0 - 2, &format!("{top:.2}"));
    spf_map::draw_text(&mut img, 2, y1 - 8, "0");
    let bin_w = (w - x0 - 10) / 5;
    for bin in 0..5 {
        let bx = x0 + bin * bin_w;
        spf_map::draw_text(
            &mut img,
            bx + bin_w / 2 - 8,
            y1 + 8,
            &format!("{}-{}", 2 * bin, 2 * bin + 2),
        );
        for (k, (s, col)) in series.iter().enumerate() {
            let v = &s.abs_by_distance[bin as usize];
            if v.is_empty() {
                continue;
            }
            let cx = bx + 12 + k as u32 * 28;
            let (p5, p25, p50, p75, p95) =
                (q(v, 0.05), q(v, 0.25), q(v, 0.5), q(v, 0.75), q(v, 0.95));
            for y in ypix(p95)..=ypix(p5) {
                img.put_pixel(cx + 10, y, Rgb(*col));
            }
            for y in ypix(p75)..=ypix(p25) {
                for x in cx..cx + 21 {
                    img.put_pixel(x, y, Rgb(*col));
                }
            }
            for x in cx..cx + 21 {
                img.put_pixel(x, ypix(p50), Rgb([0, 0, 0]));
            }
        }
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    /// One model, several seeds in seed order, and the ambiguous mix of both, which is an error.
    #[test]
    fn model_dirs_tell_one_seed_from_several_and_refuse_both() {
        let root = std::env::temp_dir().join(format!("spf-model-dirs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let touch = |p: &Path| {
            std::fs::create_dir_all(p).unwrap();
            std::fs::write(p.join("config.json"), "{}").unwrap();
        };
        let one = root.join("one");
        touch(&one);
        assert_eq!(model_dirs(&one).unwrap(), vec![one.clone()]);
        let many = root.join("many");
        for s in [10, 2, 0] {
            touch(&many.join(format!("seed_{s}")));
        }
        std::fs::create_dir_all(many.join("logs")).unwrap(); // no config.json: not a model
        let names: Vec<String> = model_dirs(&many)
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["seed_0", "seed_2", "seed_10"]);
        touch(&many);
        let err = model_dirs(&many).unwrap_err().to_string();
        assert!(
            err.contains("seed_0") && err.contains("empty folder"),
            "{err}"
        );
        let empty = root.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        assert!(model_dirs(&empty).is_err());
        std::fs::remove_dir_all(&root).unwrap();
    }

    use super::*;

    fn env_with(truth: f32, pred: f32, n: usize) -> EnvErrors {
        let mut e = EnvErrors::default();
        let (t, p, sel) = (vec![truth; n], vec![pred; n], vec![true; n]);
        e.gt.raw.add_selected(&t, &p, &sel).unwrap();
        e.frames = 1;
        e
    }

    /// `All` pools the pixels of the environments not named as domain shift: two environments
    /// with errors 1 m (3 px) and 2 m (1 px) pool to √((3·1 + 1·4)/4) m; the urban one (10 m)
    /// is scored on its own but not pooled.
    #[test]
    fn all_leaves_out_the_domain_shift_environments() {
        let mut out = BTreeMap::new();
        out.insert("meadow".to_string(), env_with(2.0, 3.0, 3));
        out.insert("forest".to_string(), env_with(2.0, 4.0, 1));
        out.insert("urban".to_string(), env_with(1.0, 11.0, 5));
        pool_all(&mut out, &["urban".to_string()]).unwrap();
        let all = &out["All"].gt.raw;
        assert_eq!(all.pixels(), 4);
        let rmse = all.rmse_m().unwrap();
        assert!((rmse - (7.0f64 / 4.0).sqrt()).abs() < 1e-6, "{rmse}");
        assert_eq!(out["urban"].gt.raw.pixels(), 5);
        assert_eq!(out["All"].frames, 2);

        // Without domain shift the urban pixels are pooled too.
        let mut out2: BTreeMap<String, EnvErrors> =
            out.into_iter().filter(|(k, _)| k != "All").collect();
        pool_all(&mut out2, &[]).unwrap();
        assert_eq!(out2["All"].gt.raw.pixels(), 9);

        // Nothing left to pool is an error, not an empty row.
        let mut only = BTreeMap::new();
        only.insert("urban".to_string(), env_with(1.0, 2.0, 1));
        assert!(pool_all(&mut only, &["urban".to_string()]).is_err());
    }
}
