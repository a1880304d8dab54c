//! The parameter store of a model: named candle `Var`s created on first use with a *seeded*
//! initialisation (candle's CPU random generator cannot be seeded), optionally from given
//! initial tensors (pretrained weights), and saved to / loaded from safetensors under the same
//! names the `VarBuilder` used.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::init::{FanInOut, NormalOrUniform};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use spf_types::rng::{Rng, fnv1a, mix64};

use crate::error::{CandleContext, NetError, Result};

/// Batch-norm running statistics: stored and saved, but not trained by the optimiser.
pub fn is_buffer(name: &str) -> bool {
    name.ends_with("running_mean") || name.ends_with("running_var")
}

/// Named variables of a model (sorted by name), created with a seeded initialisation.
#[derive(Debug, Clone)]
pub struct ParamStore {
    vars: Arc<Mutex<BTreeMap<String, Var>>>,
    initial: Arc<HashMap<String, Tensor>>,
    seed: u64,
    dtype: DType,
}

/// A tensor of `shape` drawn from `init` with a stream seeded by `seed`.
pub fn seeded_init(
    shape: &Shape,
    init: &Init,
    seed: u64,
    dtype: DType,
    dev: &Device,
) -> Result<Tensor> {
    let n = shape.elem_count();
    let mut rng = Rng::new(seed);
    let uniform = |rng: &mut Rng, lo: f64, up: f64| -> Vec<f32> {
        (0..n).map(|_| rng.range(lo, up) as f32).collect()
    };
    let normal = |rng: &mut Rng, mean: f64, std: f64| -> Vec<f32> {
        (0..n).map(|_| (mean + std * rng.normal()) as f32).collect()
    };
    let data = match *init {
        Init::Const(c) => vec![c as f32; n],
        Init::Uniform { lo, up } => uniform(&mut rng, lo, up),
        Init::Randn { mean, stdev } => normal(&mut rng, mean, stdev),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            let fan = match fan {
                FanInOut::FanIn => FanInOut::FanIn.for_shape(shape),
                FanInOut::FanOut => FanInOut::FanOut.for_shape(shape),
            };
            let std = non_linearity.gain() / (fan.max(1) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let b = 3f64.sqrt() * std;
                    uniform(&mut rng, -b, b)
                }
                NormalOrUniform::Normal => normal(&mut rng, 0.0, std),
            }
        }
    };
    Tensor::from_vec(data, shape.clone(), dev)
        .and_then(|t| t.to_dtype(dtype))
        .ctx("seeded init")
}

impl ParamStore {
    /// An empty store whose new variables are initialised from `seed`.
    pub fn new(seed: u64) -> Self {
        ParamStore {
            vars: Arc::default(),
            initial: Arc::default(),
            seed,
            dtype: DType::F32,
        }
    }

    /// An empty store that takes a variable's first value from `initial` when it holds the
    /// name (pretrained weights), and from the seeded initialisation otherwise.
    pub fn with_initial(seed: u64, initial: HashMap<String, Tensor>) -> Self {
        ParamStore {
            vars: Arc::default(),
            initial: Arc::new(initial),
            seed,
            dtype: DType::F32,
        }
    }

    /// The same (empty) store creating its variables in `dtype` instead of f32: f64 models
    /// for finite-difference gradient checks. The seeded values are drawn in f32 either way,
    /// so a model's initial weights do not depend on the dtype.
    pub fn with_dtype(mut self, dtype: DType) -> Self {
        self.dtype = dtype;
        self
    }

    /// The dtype of new variables (f32 unless [`ParamStore::with_dtype`]).
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// A `VarBuilder` (f32, or the store's [`ParamStore::dtype`]) over this store.
    pub fn var_builder(&self, device: &Device) -> VarBuilder<'static> {
        VarBuilder::from_backend(Box::new(self.clone()), self.dtype, device.clone())
    }

    /// All variables, sorted by name.
    pub fn vars(&self) -> Vec<(String, Var)> {
        let map = self.vars.lock().expect("param store lock");
        map.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
    }

    /// The variables the optimiser trains (all but batch-norm running statistics).
    pub fn trainable(&self) -> Vec<(String, Var)> {
        self.vars()
            .into_iter()
            .filter(|(k, _)| !is_buffer(k))
            .collect()
    }

    /// Number of trainable scalars.
    pub fn parameter_count(&self) -> usize {
        self.trainable().iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// Current values by name (for checkpoints).
    pub fn tensors(&self) -> Vec<(String, Tensor)> {
        self.vars()
            .into_iter()
            .map(|(k, v)| (k, v.as_tensor().clone()))
            .collect()
    }

    /// Overwrite every variable from `tensors` (names and shapes must match exactly: a
    /// checkpoint of another architecture is rejected, naming the first mismatch).
    pub fn load_from(&self, tensors: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
        let map = self.vars.lock().expect("param store lock");
        let bad = |reason: String| NetError::BadCheckpoint {
            path: path.to_owned(),
            reason,
        };
        for (name, var) in map.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| bad(format!("missing tensor `{name}`")))?;
            if t.dims() != var.dims() {
                return Err(bad(format!(
                    "tensor `{name}` has shape {:?}, the model needs {:?}",
                    t.dims(),
                    var.dims()
                )));
            }
            var.set(
                &t.to_dtype(var.dtype())
                    .ctx("load")?
                    .to_device(var.device())
                    .ctx("load")?,
            )
            .ctx("load")?;
        }
        Ok(())
    }
}

impl SimpleBackend for ParamStore {
    fn get(
        &self,
        s: Shape,
        name: &str,
        h: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut map = self.vars.lock().expect("param store lock");
        if let Some(v) = map.get(name) {
            if v.shape() != &s {
                candle_core::bail!(
                    "variable `{name}` exists with shape {:?}, requested {:?}",
                    v.shape(),
                    s
                );
            }
            return Ok(v.as_tensor().clone());
        }
        let t = match self.initial.get(name) {
            Some(t) if t.shape() == &s => t.to_dtype(dtype)?.to_device(dev)?,
            Some(t) => candle_core::bail!(
                "initial tensor `{name}` has shape {:?}, the model needs {:?}",
                t.shape(),
                s
            ),
            None => seeded_init(&s, &h, mix64(self.seed ^ fnv1a(name)), dtype, dev)
                .map_err(|e| candle_core::Error::Msg(e.to_string()))?,
        };
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        map.insert(name.to_owned(), var);
        Ok(out)
    }

    fn get_unchecked(
        &self,
        name: &str,
        _dtype: DType,
        _dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let map = self.vars.lock().expect("param store lock");
        map.get(name)
            .map(|v| v.as_tensor().clone())
            .ok_or_else(|| candle_core::Error::Msg(format!("no variable `{name}`")))
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars
            .lock()
            .expect("param store lock")
            .contains_key(name)
            || self.initial.contains_key(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let dev = Device::Cpu;
        let draw = |seed| {
            let p = ParamStore::new(seed);
            let vb = p.var_builder(&dev);
            let w = vb
                .get_with_hints(
                    (4, 3, 3, 3),
                    "conv.weight",
                    candle_nn::init::DEFAULT_KAIMING_UNIFORM,
                )
                .unwrap();
            w.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        // Kaiming uniform (ReLU gain √2): bound = √2·√3/√fan_in, fan_in = 3·3·3 = 27.
        let bound = (6.0f32 / 27.0).sqrt();
        let w = draw(1);
        assert!(w.iter().all(|x| x.abs() <= bound));
        assert!(w.iter().any(|x| x.abs() > 0.5 * bound));
    }

    #[test]
    fn initial_tensors_seed_variables_and_wrong_shapes_are_rejected() {
        let dev = Device::Cpu;
        let mut init = HashMap::new();
        init.insert("a".to_owned(), Tensor::new(&[1f32, 2.0], &dev).unwrap());
        let p = ParamStore::with_initial(0, init);
        let vb = p.var_builder(&dev);
        let a = vb.get(2, "a").unwrap();
        assert_eq!(a.to_vec1::<f32>().unwrap(), vec![1.0, 2.0]);
        assert!(vb.get(3, "a").is_err());
        assert_eq!(p.parameter_count(), 2);
    }
}
