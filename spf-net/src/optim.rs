//! AdamW with decoupled weight decay, the OneCycle learning-rate schedule (cosine, with β1
//! cycling) and global gradient-norm clipping (reference notes C3). Written here rather than
//! taken from candle-nn because its optimiser state must go into resumable checkpoints.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::config::TrainConfig;
use crate::error::{CandleContext, Result};

/// OneCycle (PyTorch `OneCycleLR`, `anneal_strategy="cos"`, `three_phase=False`): lr rises from
/// max/div to max over the first `pct_start` of the steps and falls to max/div/final_div; β1
/// moves the opposite way between `beta1_max` and `beta1_min`. Returns (lr, β1) at `step`.
pub fn one_cycle(t: &TrainConfig, step: usize) -> (f64, f64) {
    let total = t.steps.max(1) as f64;
    let initial = t.max_lr / t.div_factor;
    let min = initial / t.final_div_factor;
    // PyTorch's phase ends: pct_start·total − 1 and total − 1.
    let up_end = (t.pct_start * total - 1.0).max(0.0);
    let down_end = total - 1.0;
    let cos =
        |a: f64, b: f64, pct: f64| b + (a - b) / 2.0 * ((std::f64::consts::PI * pct).cos() + 1.0);
    let s = step as f64;
    if s <= up_end && up_end > 0.0 {
        let p = s / up_end;
        (cos(initial, t.max_lr, p), cos(t.beta1_max, t.beta1_min, p))
    } else {
        let p = ((s - up_end) / (down_end - up_end).max(1.0)).clamp(0.0, 1.0);
        (cos(t.max_lr, min, p), cos(t.beta1_min, t.beta1_max, p))
    }
}

/// AdamW state for a list of named variables.
#[derive(Debug)]
pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: Vec<Var>,
    v: Vec<Var>,
    /// Steps taken.
    pub step: usize,
}

/// What one optimiser step did.
#[derive(Debug, Clone, Copy)]
pub struct StepReport {
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

impl AdamW {
    /// Zero moments for `vars`.
    pub fn new(vars: Vec<(String, Var)>) -> Result<Self> {
        let ctx = "adamw init";
        let zeros = |v: &Var| Var::zeros(v.shape(), v.dtype(), v.device()).ctx(ctx);
        let m = vars.iter().map(|(_, v)| zeros(v)).collect::<Result<_>>()?;
        let v = vars.iter().map(|(_, v)| zeros(v)).collect::<Result<_>>()?;
        Ok(AdamW {
            vars,
            m,
            v,
            step: 0,
        })
    }

    /// Moments by name (`NAME.adam_m`, `NAME.adam_v`) for checkpoints.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.vars.len());
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.push((format!("{name}.adam_m"), self.m[i].as_tensor().clone()));
            out.push((format!("{name}.adam_v"), self.v[i].as_tensor().clone()));
        }
        out
    }

    /// Restore moments saved by [`AdamW::state`]; `get` looks a tensor up by name.
    pub fn load_state(&mut self, step: usize, get: impl Fn(&str) -> Option<Tensor>) -> Result<()> {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            for (suffix, slot) in [("adam_m", &self.m[i]), ("adam_v", &self.v[i])] {
                let key = format!("{name}.{suffix}");
                let t = get(&key).ok_or_else(|| crate::NetError::BadConfig {
                    field: "checkpoint".into(),
                    reason: format!("optimiser state `{key}` is missing"),
                })?;
                slot.set(&t).ctx("adamw state")?;
            }
        }
        self.step = step;
        Ok(())
    }

    /// Clip the global gradient norm to `t.clip_grad_norm` and take one step at the OneCycle
    /// lr/β1 of the current step count.
    pub fn step(&mut self, grads: &GradStore, t: &TrainConfig) -> Result<StepReport> {
        let ctx = "adamw step";
        let (lr, beta1) = one_cycle(t, self.step);
        let mut sq = 0f64;
        for (_, v) in &self.vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                sq += g
                    .sqr()
                    .and_then(|x| x.sum_all())
                    .and_then(|x| x.to_scalar::<f32>())
                    .ctx(ctx)? as f64;
            }
        }
        let norm = sq.sqrt();
        let scale = if t.clip_grad_norm > 0.0 && norm > t.clip_grad_norm {
            t.clip_grad_norm / (norm + 1e-6)
        } else {
            1.0
        };
        self.step += 1;
        let k = self.step as f64;
        let (b1, b2) = (beta1, t.beta2);
        // Bias correction uses the step's β1, as PyTorch does under momentum cycling.
        let c1 = 1.0 - b1.powf(k);
        let c2 = 1.0 - b2.powf(k);
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let lr = if name.starts_with("encoder.") {
                lr * t.encoder_lr_scale
            } else {
                lr
            };
            let g = (g * scale).ctx(ctx)?;
            let m =
                ((self.m[i].as_tensor() * b1).ctx(ctx)? + (&g * (1.0 - b1)).ctx(ctx)?).ctx(ctx)?;
            let v = ((self.v[i].as_tensor() * b2).ctx(ctx)?
                + (g.sqr().ctx(ctx)? * (1.0 - b2)).ctx(ctx)?)
            .ctx(ctx)?;
            let denom = ((&v / c2).ctx(ctx)?.sqrt().ctx(ctx)? + t.eps).ctx(ctx)?;
            let update = ((&m / c1).ctx(ctx)? / denom).ctx(ctx)?;
            let decayed = (var.as_tensor() * (1.0 - lr * t.weight_decay)).ctx(ctx)?;
            var.set(&(decayed - (update * lr).ctx(ctx)?).ctx(ctx)?)
                .ctx(ctx)?;
            self.m[i].set(&m).ctx(ctx)?;
            self.v[i].set(&v).ctx(ctx)?;
        }
        Ok(StepReport {
            lr,
            grad_norm: norm,
        })
    }
}

/// Exponential moving average of the weights (Polyak averaging; not in the paper).
///
/// After every optimiser step, a = d·a + (1 − d)·w for every variable (the batch-norm running
/// statistics included, as they belong to the weights they were gathered with), with the decay
/// warmed up as d = min(`decay`, (1 + n)/(10 + n)) after n updates so that the average leaves
/// the initial weights within the first steps. With batch 2 the weights of one step are a noisy
/// sample of the optimiser's path; their average over the last ≈ 1/(1 − d) steps is what is
/// validated and saved.
#[derive(Debug)]
pub struct WeightAverage {
    decay: f64,
    vars: Vec<(String, Var)>,
    avg: Vec<Tensor>,
    /// Updates taken.
    pub updates: usize,
}

impl WeightAverage {
    /// Start the average at the current values of `vars` with the decay `decay` in [0, 1).
    pub fn new(vars: Vec<(String, Var)>, decay: f64) -> Result<Self> {
        let avg = vars
            .iter()
            .map(|(_, v)| v.as_tensor().detach().copy().ctx("weight average init"))
            .collect::<Result<_>>()?;
        Ok(WeightAverage {
            decay,
            vars,
            avg,
            updates: 0,
        })
    }

    /// The decay the next update uses.
    pub fn current_decay(&self) -> f64 {
        let n = self.updates as f64;
        self.decay.min((1.0 + n) / (10.0 + n))
    }

    /// Fold the variables' current values into the average.
    pub fn update(&mut self) -> Result<()> {
        let ctx = "weight average";
        let d = self.current_decay();
        for (a, (_, v)) in self.avg.iter_mut().zip(&self.vars) {
            let w = v.as_tensor().detach();
            *a = ((&*a * d).ctx(ctx)? + (w * (1.0 - d)).ctx(ctx)?).ctx(ctx)?;
        }
        self.updates += 1;
        Ok(())
    }

    /// The averaged weights under the variables' names (for `best`/`model` files).
    pub fn tensors(&self) -> Vec<(String, Tensor)> {
        self.vars
            .iter()
            .zip(&self.avg)
            .map(|((k, _), a)| (k.clone(), a.clone()))
            .collect()
    }

    /// The average for resumable checkpoints, as `NAME.weight_average`.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.tensors()
            .into_iter()
            .map(|(k, a)| (format!("{k}.weight_average"), a))
            .collect()
    }

    /// Restore the average saved by [`WeightAverage::state`] after `updates` updates.
    pub fn load_state(
        &mut self,
        updates: usize,
        get: impl Fn(&str) -> Option<Tensor>,
    ) -> Result<()> {
        for (a, (name, _)) in self.avg.iter_mut().zip(&self.vars) {
            let key = format!("{name}.weight_average");
            *a = get(&key).ok_or_else(|| crate::NetError::BadConfig {
                field: "checkpoint".into(),
                reason: format!("weight average `{key}` is missing"),
            })?;
        }
        self.updates = updates;
        Ok(())
    }

    /// Run `f` with the variables set to the average, then put their own values back.
    pub fn with_average<T>(&self, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let ctx = "weight average swap";
        let live: Vec<Tensor> = self
            .vars
            .iter()
            .map(|(_, v)| v.as_tensor().detach().copy().ctx(ctx))
            .collect::<Result<_>>()?;
        for (a, (_, v)) in self.avg.iter().zip(&self.vars) {
            v.set(a).ctx(ctx)?;
        }
        let out = f();
        for (w, (_, v)) in live.iter().zip(&self.vars) {
            v.set(w).ctx(ctx)?;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn one_cycle_hits_its_corners() {
        let t = TrainConfig {
            steps: 1000,
            ..TrainConfig::default()
        };
        // Start max/25, peak max at step 0.3·1000 − 1 = 299, end max/25/100 (PyTorch OneCycleLR).
        let (lr0, b0) = one_cycle(&t, 0);
        assert!((lr0 - 3.57e-4 / 25.0).abs() < 1e-12 && (b0 - 0.95).abs() < 1e-12);
        let (lr1, b1) = one_cycle(&t, 299);
        assert!((lr1 - 3.57e-4).abs() < 1e-12 && (b1 - 0.85).abs() < 1e-12);
        let (lr2, b2) = one_cycle(&t, 999);
        assert!((lr2 - 3.57e-4 / 2500.0).abs() < 1e-12 && (b2 - 0.95).abs() < 1e-12);
        assert!(one_cycle(&t, 150).0 > lr0 && one_cycle(&t, 600).0 < lr1);
    }

    /// Global-norm clipping: above the clip value c every gradient is scaled by c/‖g‖ (‖g‖ the
    /// L2 norm over all tensors together), below it nothing changes. Adam's first step is
    /// scale-invariant, so the clipped gradient is read from the first moment after one step,
    /// m = (1 − β1)·g.
    #[test]
    fn clipping_rescales_the_global_norm_to_the_clip_value_and_only_above_it() {
        let dev = Device::Cpu;
        // Two tensors with gradients (3, −4) and (12): ‖g‖ = √(9 + 16 + 144) = 13 (the
        // per-tensor norms are 5 and 12, so per-tensor clipping would give other values).
        let g = [3f32, -4.0, 12.0];
        let first_moments = |clip: f64| -> (Vec<f32>, StepReport, f64) {
            let a = Var::from_slice(&[0.5f32, 0.25], 2, &dev).unwrap();
            let b = Var::from_slice(&[1f32], 1, &dev).unwrap();
            let loss = ((a.as_tensor() * &Tensor::new(&g[..2], &dev).unwrap())
                .unwrap()
                .sum_all()
                .unwrap()
                + (b.as_tensor() * &Tensor::new(&g[2..], &dev).unwrap())
                    .unwrap()
                    .sum_all()
                    .unwrap())
            .unwrap();
            let grads = loss.backward().unwrap();
            let t = TrainConfig {
                steps: 10,
                clip_grad_norm: clip,
                ..TrainConfig::default()
            };
            let mut opt = AdamW::new(vec![("a".into(), a), ("b".into(), b)]).unwrap();
            let rep = opt.step(&grads, &t).unwrap();
            let m: Vec<f32> = opt
                .state()
                .iter()
                .filter(|(k, _)| k.ends_with(".adam_m"))
                .flat_map(|(_, m)| m.to_vec1::<f32>().unwrap())
                .collect();
            // β1 of step 0: OneCycle starts at beta1_max.
            (m, rep, 1.0 - one_cycle(&t, 0).1)
        };
        let norm = |v: &[f32]| v.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
        // Above: c = 1.3 → g · 1.3/13 = (0.3, −0.4, 1.2), global norm 1.3.
        let (m, rep, k) = first_moments(1.3);
        assert!((rep.grad_norm - 13.0).abs() < 1e-5, "{}", rep.grad_norm);
        let clipped: Vec<f32> = m.iter().map(|m| m / k as f32).collect();
        for (c, want) in clipped.iter().zip([0.3, -0.4, 1.2]) {
            assert!((c - want).abs() < 1e-5, "{clipped:?}");
        }
        assert!((norm(&clipped) - 1.3).abs() < 1e-5, "{}", norm(&clipped));
        // Below (c = 20 > 13) and off (c = 0): the gradient itself.
        for clip in [20.0, 0.0] {
            let (m, rep, k) = first_moments(clip);
            assert!((rep.grad_norm - 13.0).abs() < 1e-5);
            for (m, want) in m.iter().zip(g) {
                assert!((m / k as f32 - want).abs() < 1e-5, "clip {clip}: {m}");
            }
        }
    }

    #[test]
    fn adamw_first_step_moves_by_lr_against_the_gradient_sign() {
        // Adam's first step is −lr·sign(g) (m̂ = g, v̂ = g²), plus the decay −lr·wd·x.
        let dev = Device::Cpu;
        let x = Var::from_slice(&[1f32, -2.0], 2, &dev).unwrap();
        let loss = (x.as_tensor() * &Tensor::new(&[3f32, -0.5], &dev).unwrap())
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        let t = TrainConfig {
            steps: 10,
            clip_grad_norm: 0.0,
            weight_decay: 0.1,
            ..TrainConfig::default()
        };
        let mut opt = AdamW::new(vec![("x".into(), x.clone())]).unwrap();
        let rep = opt.step(&grads, &t).unwrap();
        let lr = rep.lr;
        let got = x.as_tensor().to_vec1::<f32>().unwrap();
        let want = [1.0 * (1.0 - lr * 0.1) - lr, -2.0 * (1.0 - lr * 0.1) + lr];
        for (g, w) in got.iter().zip(want) {
            assert!((*g as f64 - w).abs() < 1e-6, "{g} vs {w}");
        }
        assert!((rep.grad_norm - (9.25f64).sqrt()).abs() < 1e-5);
    }

    /// a₀ = w₀; each update a = d·a + (1 − d)·w with d = min(decay, (1 + n)/(10 + n)): 0.1, then
    /// 2/11, …, reaching `decay` = 0.5 from n = 8 on ((1 + 8)/(10 + 8) = 0.5).
    #[test]
    fn weight_average_follows_its_formula_swaps_back_and_restores() {
        let dev = Device::Cpu;
        let x = Var::from_slice(&[1f32, 2.0], 2, &dev).unwrap();
        let mut wa = WeightAverage::new(vec![("x".into(), x.clone())], 0.5).unwrap();
        let set = |v: [f32; 2]| x.set(&Tensor::new(&v, &dev).unwrap()).unwrap();
        let avg = |wa: &WeightAverage| wa.tensors()[0].1.to_vec1::<f32>().unwrap();
        let close =
            |a: &[f32], b: &[f64]| a.iter().zip(b).all(|(x, y)| (*x as f64 - y).abs() < 1e-6);
        set([3.0, 6.0]);
        wa.update().unwrap();
        assert!(close(&avg(&wa), &[2.8, 5.6]), "{:?}", avg(&wa));
        set([0.0, 0.0]);
        wa.update().unwrap();
        let d = 2.0 / 11.0;
        assert!(close(&avg(&wa), &[2.8 * d, 5.6 * d]), "{:?}", avg(&wa));
        let mut want = [2.8 * d, 5.6 * d];
        for n in 2..12 {
            let d = 0.5f64.min((1.0 + n as f64) / (10.0 + n as f64));
            assert_eq!(wa.current_decay(), d);
            set([1.0, -1.0]);
            wa.update().unwrap();
            want = [d * want[0] + (1.0 - d), d * want[1] - (1.0 - d)];
        }
        assert_eq!(wa.current_decay(), 0.5);
        assert!(close(&avg(&wa), &want), "{:?} vs {want:?}", avg(&wa));
        // Inside `with_average` the variable holds the average; afterwards its own value.
        let inside = wa
            .with_average(|| Ok(x.as_tensor().to_vec1::<f32>().unwrap()))
            .unwrap();
        assert_eq!(inside, avg(&wa));
        assert_eq!(x.as_tensor().to_vec1::<f32>().unwrap(), [1.0, -1.0]);
        // The checkpoint state restores the average and the update count (hence the decay).
        let state: std::collections::HashMap<String, Tensor> = wa.state().into_iter().collect();
        assert!(state.contains_key("x.weight_average"));
        let mut back = WeightAverage::new(vec![("x".into(), x.clone())], 0.5).unwrap();
        assert!(back.load_state(12, |_| None).is_err());
        back.load_state(12, |k| state.get(k).cloned()).unwrap();
        assert_eq!(avg(&back), avg(&wa));
        assert_eq!(back.current_decay(), wa.current_decay());
    }

    #[test]
    fn encoder_parameters_step_at_the_scaled_rate() {
        // The same first step as above (−lr·sign(g), decay −lr·wd·x) with the encoder's lr
        // scaled by 0.25 and the decoder's not; 0 freezes the encoder.
        let dev = Device::Cpu;
        for scale in [0.25, 0.0] {
            let enc = Var::from_slice(&[1f32], 1, &dev).unwrap();
            let dec = Var::from_slice(&[1f32], 1, &dev).unwrap();
            let loss = ((enc.as_tensor() * 3.0).unwrap() + (dec.as_tensor() * 3.0).unwrap())
                .unwrap()
                .sum_all()
                .unwrap();
            let grads = loss.backward().unwrap();
            let t = TrainConfig {
                steps: 10,
                clip_grad_norm: 0.0,
                weight_decay: 0.1,
                encoder_lr_scale: scale,
                ..TrainConfig::default()
            };
            let vars = vec![
                ("encoder.stem.weight".into(), enc.clone()),
                ("decoder.head.weight".into(), dec.clone()),
            ];
            let mut opt = AdamW::new(vars).unwrap();
            let lr = opt.step(&grads, &t).unwrap().lr;
            for (v, lr) in [(&enc, lr * scale), (&dec, lr)] {
                let got = v.as_tensor().to_vec1::<f32>().unwrap()[0] as f64;
                let want = (1.0 - lr * 0.1) - lr;
                assert!((got - want).abs() < 1e-7, "scale {scale}: {got} vs {want}");
            }
        }
    }
}
