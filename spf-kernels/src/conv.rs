//! 2-D convolution (dense, grouped, depthwise) as a candle `CustomOp2` with kernel backward
//! passes, and the fused conv + bias + activation op for inference and for training.

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};

use crate::conv_engine::{self, Activation, ConvGeom};
use crate::error::{KernelError, Result};
use crate::float::Float;
use crate::norm::OutputActGrad;
use crate::simd::Level;
use crate::util::{PairKernel, data, dims4, dtype_err, run_pair, same_dtype};

/// Geometry of a 2-D convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2dSpec {
    /// Stride (rows, cols), ≥ 1.
    pub stride: [usize; 2],
    /// Dilation (rows, cols), ≥ 1.
    pub dilation: [usize; 2],
    /// Zero padding (top, bottom, left, right); asymmetric for TF "SAME".
    pub padding: [usize; 4],
    /// Channel groups (1 = dense, C = depthwise).
    pub groups: usize,
}

impl Default for Conv2dSpec {
    fn default() -> Self {
        Conv2dSpec {
            stride: [1, 1],
            dilation: [1, 1],
            padding: [0; 4],
            groups: 1,
        }
    }
}

impl Conv2dSpec {
    /// Symmetric padding `pad`, stride 1, dense.
    pub fn padded(pad: usize) -> Self {
        Conv2dSpec {
            padding: [pad; 4],
            ..Default::default()
        }
    }

    /// Validate against an input [n, cin, h, w] and weight [cout, cin/groups, kh, kw].
    fn geom(&self, op: &'static str, x: [usize; 4], w: [usize; 4]) -> Result<ConvGeom> {
        let [n, cin, h, wd] = x;
        let [cout, cin_g, kh, kw] = w;
        let param = |param, reason: String| KernelError::Param { op, param, reason };
        if self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(param(
                "stride/dilation",
                format!("{:?} / {:?} must be ≥ 1", self.stride, self.dilation),
            ));
        }
        if self.groups == 0 || cin % self.groups != 0 || cout % self.groups != 0 {
            return Err(param(
                "groups",
                format!("{} does not divide cin {cin} and cout {cout}", self.groups),
            ));
        }
        if cin_g * self.groups != cin || kh == 0 || kw == 0 {
            return Err(KernelError::Shape {
                op,
                what: "weight",
                got: w.to_vec(),
                expected: format!(
                    "[cout, {}, kh ≥ 1, kw ≥ 1] for {cin} input channels in {} groups",
                    cin / self.groups,
                    self.groups
                ),
            });
        }
        if n == 0 || h == 0 || wd == 0 {
            return Err(KernelError::Shape {
                op,
                what: "input",
                got: x.to_vec(),
                expected: "non-empty".into(),
            });
        }
        let p = self.padding.map(|v| v as isize);
        let g = ConvGeom {
            n,
            cin,
            h,
            w: wd,
            cout,
            kh,
            kw,
            stride: self.stride,
            dilation: self.dilation,
            pad: p,
            groups: self.groups,
            up: [1, 1],
        };
        if g.out_hw().is_none() {
            return Err(KernelError::Shape {
                op,
                what: "input",
                got: x.to_vec(),
                expected: format!(
                    "padded size ≥ the dilated {kh}×{kw} kernel (padding {:?}, dilation {:?})",
                    self.padding, self.dilation
                ),
            });
        }
        Ok(g)
    }
}

fn check(op: &'static str, x: &Tensor, w: &Tensor, spec: &Conv2dSpec) -> Result<ConvGeom> {
    let xd = dims4(op, "input", x)?;
    let wd = dims4(op, "weight", w)?;
    same_dtype(op, x, w)?;
    spec.geom(op, xd, wd)
}

fn dims_of(l: &Layout) -> candle_core::Result<[usize; 4]> {
    let (a, b, c, d) = l.shape().dims4()?;
    Ok([a, b, c, d])
}

/// The output gradient of a backward op must have the forward output's shape [N, Cout, Ho, Wo].
fn check_output_grad(op: &'static str, g: &ConvGeom, dy: &Layout) -> candle_core::Result<()> {
    let expect = g.out_hw().map(|[a, b]| [g.n, g.cout, a, b]);
    if expect != Some(dims_of(dy)?) {
        return Err(KernelError::Shape {
            op,
            what: "output gradient",
            got: dy.dims().to_vec(),
            expected: format!("{expect:?}"),
        }
        .into());
    }
    Ok(())
}

/// `x` [N, Cin, H, W] ⊛ `weight` [Cout, Cin/groups, kh, kw] → [N, Cout, OH, OW] (cross-correlation,
/// as PyTorch's `conv2d`), differentiable in both operands.
pub fn conv2d(x: &Tensor, weight: &Tensor, spec: &Conv2dSpec) -> Result<Tensor> {
    check("conv2d", x, weight, spec)?;
    let op = Conv2dOp {
        spec: *spec,
        level: Level::detected(),
    };
    Ok(x.contiguous()?.apply_op2(&weight.contiguous()?, op)?)
}

/// Error unless `bias` has x's dtype and one value per output channel of `g`.
fn check_bias(op: &'static str, x: &Tensor, bias: &Tensor, g: &ConvGeom) -> Result<()> {
    same_dtype(op, x, bias)?;
    if bias.dims() != [g.cout] {
        return Err(KernelError::Shape {
            op,
            what: "bias",
            got: bias.dims().to_vec(),
            expected: format!("[{}]", g.cout),
        });
    }
    Ok(())
}

/// Inference-only `act(conv2d(x, weight) + bias)` in one pass (bias and activation applied while
/// the output rows are in cache). No gradient flows through the result.
pub fn conv2d_bias_act(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    act: Activation,
    spec: &Conv2dSpec,
) -> Result<Tensor> {
    let g = check("conv2d_bias_act", x, weight, spec)?;
    let bias = match bias {
        None => None,
        Some(b) => {
            check_bias("conv2d_bias_act", x, b, &g)?;
            Some(b.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?)
        }
    };
    let op = Conv2dFused {
        spec: *spec,
        bias,
        act,
        level: Level::detected(),
    };
    Ok(x.contiguous()?
        .apply_op2_no_bwd(&weight.contiguous()?, &op)?)
}

/// `act(conv2d(x, weight) + bias)` in one pass, differentiable in `x`, `weight` and `bias`: the
/// training form of [`conv2d_bias_act`]. The graph keeps only the activated output, and the
/// backward takes act' from it (dz = dy·act'(y) and the bias gradient Σ dz in one pass, then
/// the convolution's two gradients from dz), where [`conv2d`] followed by
/// [`crate::bias_act`] keeps the pre-activation too, a pass and a graph node more per layer
/// (each node's gradient is a fresh zero tensor plus an add in candle's backprop). Activations
/// whose derivative the output does not give (SiLU, LeakyReLU with a negative slope) take that
/// unfused path; both give the same values up to the rounding of the bias addition.
pub fn conv2d_bias_act_train(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    act: Activation,
    spec: &Conv2dSpec,
) -> Result<Tensor> {
    let op = "conv2d_bias_act_train";
    let g = check(op, x, weight, spec)?;
    check_bias(op, x, bias, &g)?;
    if !act.invertible_from_output() {
        return crate::bias_act(&conv2d(x, weight, spec)?, bias, act);
    }
    let op = Conv2dBiasAct {
        spec: *spec,
        act,
        level: Level::detected(),
    };
    Ok(x.contiguous()?
        .apply_op3(&weight.contiguous()?, &bias.contiguous()?, op)?)
}

/// (x, w, bias) → act(x ⊛ w + bias), with its backward ([`conv2d_bias_act_train`]).
#[derive(Debug, Clone, Copy)]
struct Conv2dBiasAct {
    spec: Conv2dSpec,
    act: Activation,
    level: Level,
}

impl CustomOp3 for Conv2dBiasAct {
    fn name(&self) -> &'static str {
        "spf-conv2d-bias-act-train"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "conv2d_bias_act_train";
        let g = self.spec.geom(op, dims_of(l1)?, dims_of(l2)?)?;
        let [oh, ow] = g.out_hw().unwrap_or([0, 0]);
        let bias: Vec<f64> = match s3 {
            CpuStorage::F32(_) => data::<f32>(op, s3, l3)?
                .iter()
                .map(|&v| f64::from(v))
                .collect(),
            CpuStorage::F64(_) => data::<f64>(op, s3, l3)?.to_vec(),
            other => return Err(dtype_err(op, other).into()),
        };
        let pass = Pass::Forward {
            bias: Some(&bias),
            act: self.act,
        };
        let out = run_pair(&Engine(self.level, &g, pass), op, (s1, l1), (s2, l2))?;
        Ok((out, Shape::from((g.n, g.cout, oh, ow))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (grad, y) = (grad.contiguous()?, y.contiguous()?);
        let packed = y.apply_op2_no_bwd(&grad, &OutputActGrad { act: self.act })?;
        let total = y.elem_count();
        let dz = packed.narrow(0, 0, total)?.reshape(y.shape())?;
        let db = b
            .track_op()
            .then(|| packed.narrow(0, total, b.elem_count()))
            .transpose()?;
        let (dx, dw) = Conv2dOp {
            spec: self.spec,
            level: self.level,
        }
        .grads(x, w, &dz)?;
        Ok((dx, dw, db))
    }
}

#[derive(Debug, Clone, Copy)]
struct Conv2dOp {
    spec: Conv2dSpec,
    level: Level,
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "spf-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.spec.geom("conv2d", dims_of(l1)?, dims_of(l2)?)?;
        let [oh, ow] = g.out_hw().unwrap_or([0, 0]);
        let pass = Pass::Forward {
            bias: None,
            act: Activation::None,
        };
        let out = run_pair(&Engine(self.level, &g, pass), "conv2d", (s1, l1), (s2, l2))?;
        Ok((out, Shape::from((g.n, g.cout, oh, ow))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        self.grads(x, w, &grad.contiguous()?)
    }
}

impl Conv2dOp {
    /// (dx, dw) from the output gradient `grad` (contiguous).
    fn grads(
        &self,
        x: &Tensor,
        w: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (x, w) = (x.contiguous()?, w.contiguous()?);
        // Only the gradients the graph uses: none for an input that is neither a variable nor
        // computed from one (the network's input image), or for frozen weights.
        let dx = x
            .track_op()
            .then(|| {
                grad.apply_op2_no_bwd(
                    &w,
                    &ConvInputGrad {
                        spec: self.spec,
                        x_dims: x.dims4()?.into(),
                        level: self.level,
                    },
                )
            })
            .transpose()?;
        let dw = w
            .track_op()
            .then(|| {
                x.apply_op2_no_bwd(
                    grad,
                    &ConvWeightGrad {
                        spec: self.spec,
                        w_dims: w.dims4()?.into(),
                        level: self.level,
                    },
                )
            })
            .transpose()?;
        Ok((dx, dw))
    }
}

/// Which convolution pass an [`Engine`] runs on its (a, b) operands.
#[derive(Clone, Copy)]
enum Pass<'a> {
    /// (x, w) → act(x ⊛ w + bias); the bias is converted to the operands' type.
    Forward {
        bias: Option<&'a [f64]>,
        act: Activation,
    },
    /// (dy, w) → dx.
    InputGrad,
    /// (x, dy) → dw.
    WeightGrad,
}

/// One pass of the convolution engine at a SIMD level and geometry.
struct Engine<'a>(Level, &'a ConvGeom, Pass<'a>);

impl PairKernel for Engine<'_> {
    fn run<T: Float>(&self, a: &[T], b: &[T]) -> Vec<T> {
        let Engine(level, g, pass) = *self;
        match pass {
            Pass::Forward { bias, act } => {
                let bias: Option<Vec<T>> =
                    bias.map(|b| b.iter().map(|&v| T::from_f64(v)).collect());
                conv_engine::forward(level, g, a, b, bias.as_deref(), act)
            }
            Pass::InputGrad => conv_engine::input_grad(level, g, a, b),
            Pass::WeightGrad => conv_engine::weight_grad(level, g, a, b),
        }
    }
}

/// Shape tuple → array.
struct Dims4([usize; 4]);
impl From<(usize, usize, usize, usize)> for Dims4 {
    fn from((a, b, c, d): (usize, usize, usize, usize)) -> Self {
        Dims4([a, b, c, d])
    }
}

/// dy [N, Cout, OH, OW], w → dx [N, Cin, H, W].
struct ConvInputGrad {
    spec: Conv2dSpec,
    x_dims: Dims4,
    level: Level,
}

impl CustomOp2 for ConvInputGrad {
    fn name(&self) -> &'static str {
        "spf-conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "conv2d input gradient";
        let g = self.spec.geom(op, self.x_dims.0, dims_of(l2)?)?;
        check_output_grad(op, &g, l1)?;
        let out = run_pair(
            &Engine(self.level, &g, Pass::InputGrad),
            op,
            (s1, l1),
            (s2, l2),
        )?;
        Ok((out, Shape::from(self.x_dims.0.to_vec())))
    }
}

/// x [N, Cin, H, W], dy → dw [Cout, Cin/groups, kh, kw].
struct ConvWeightGrad {
    spec: Conv2dSpec,
    w_dims: Dims4,
    level: Level,
}

impl CustomOp2 for ConvWeightGrad {
    fn name(&self) -> &'static str {
        "spf-conv2d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "conv2d weight gradient";
        let g = self.spec.geom(op, dims_of(l1)?, self.w_dims.0)?;
        check_output_grad(op, &g, l2)?;
        let out = run_pair(
            &Engine(self.level, &g, Pass::WeightGrad),
            op,
            (s1, l1),
            (s2, l2),
        )?;
        Ok((out, Shape::from(self.w_dims.0.to_vec())))
    }
}

#[derive(Debug)]
struct Conv2dFused {
    spec: Conv2dSpec,
    bias: Option<Vec<f64>>,
    act: Activation,
    level: Level,
}

impl CustomOp2 for Conv2dFused {
    fn name(&self) -> &'static str {
        "spf-conv2d-bias-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "conv2d_bias_act";
        let g = self.spec.geom(op, dims_of(l1)?, dims_of(l2)?)?;
        let [oh, ow] = g.out_hw().unwrap_or([0, 0]);
        let pass = Pass::Forward {
            bias: self.bias.as_deref(),
            act: self.act,
        };
        let out = run_pair(&Engine(self.level, &g, pass), op, (s1, l1), (s2, l2))?;
        Ok((out, Shape::from((g.n, g.cout, oh, ow))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Every SIMD level gives the portable loops' result (forward, both gradients) on a shape
    /// with channel and column remainders, stride 2, dilation and groups.
    #[test]
    fn simd_levels_agree_with_portable() -> Result<()> {
        let dev = Device::Cpu;
        for (spec, cin, cout, groups) in [
            (
                Conv2dSpec {
                    padding: [1, 2, 0, 1],
                    ..Default::default()
                },
                5,
                7,
                1,
            ),
            (
                Conv2dSpec {
                    stride: [2, 2],
                    padding: [1, 1, 1, 1],
                    ..Default::default()
                },
                6,
                9,
                3,
            ),
            (
                Conv2dSpec {
                    dilation: [2, 1],
                    padding: [2, 2, 1, 1],
                    ..Default::default()
                },
                3,
                4,
                1,
            ),
            (
                Conv2dSpec {
                    stride: [2, 1],
                    padding: [2, 2, 2, 2],
                    groups: 8,
                    ..Default::default()
                },
                8,
                8,
                8,
            ),
        ] {
            let spec = Conv2dSpec { groups, ..spec };
            let x = Tensor::randn(0f32, 1.0, (2, cin, 13, 37), &dev)?;
            let w = Tensor::randn(0f32, 1.0, (cout, cin / groups, 3, 3), &dev)?;
            let g = check("test", &x, &w, &spec)?;
            let xs = x.flatten_all()?.to_vec1::<f32>()?;
            let ws = w.flatten_all()?.to_vec1::<f32>()?;
            let y0 = conv_engine::forward(Level::Portable, &g, &xs, &ws, None, Activation::None);
            let dx0 = conv_engine::input_grad(Level::Portable, &g, &y0, &ws);
            let dw0 = conv_engine::weight_grad(Level::Portable, &g, &xs, &y0);
            for level in Level::available() {
                let y = conv_engine::forward(level, &g, &xs, &ws, None, Activation::None);
                let dx = conv_engine::input_grad(level, &g, &y0, &ws);
                let dw = conv_engine::weight_grad(level, &g, &xs, &y0);
                for (name, a, b) in [("y", &y, &y0), ("dx", &dx, &dx0), ("dw", &dw, &dw0)] {
                    let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
                    let err = a
                        .iter()
                        .zip(b.iter())
                        .fold(0f32, |m, (p, q)| m.max((p - q).abs()));
                    // f32 sums of ≤ 2·13·37·9 products reordered: relative 1e-5 of the largest value.
                    assert!(
                        err <= 1e-5 * scale,
                        "{level:?} {name} {spec:?}: {err} vs scale {scale}"
                    );
                }
            }
        }
        Ok(())
    }

    /// Largest |a − b| of f32 results against f64 references.
    fn f32_err(a: &[f32], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .fold(0f64, |m, (p, q)| m.max((f64::from(*p) - q).abs()))
    }

    /// The backward computes only the gradients the graph tracks: none for a plain input
    /// tensor, and the weight gradient is the same whether or not the input is a variable.
    #[test]
    fn backward_skips_untracked_operands() -> Result<()> {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (1, 3, 6, 7), &dev)?;
        let w = candle_core::Var::randn(0f32, 1.0, (4, 3, 3, 3), &dev)?;
        let spec = Conv2dSpec::padded(1);
        let g_plain = conv2d(&x, &w, &spec)?.sqr()?.sum_all()?.backward()?;
        assert!(g_plain.get(&x).is_none());
        let xv = candle_core::Var::from_tensor(&x)?;
        let g_var = conv2d(&xv, &w, &spec)?.sqr()?.sum_all()?.backward()?;
        assert!(g_var.get(&xv).is_some());
        let (a, b) = (g_plain.get(&w).unwrap(), g_var.get(&w).unwrap());
        assert_eq!(
            a.flatten_all()?.to_vec1::<f32>()?,
            b.flatten_all()?.to_vec1::<f32>()?
        );
        Ok(())
    }

    /// 1×1 convolutions read the input in place (`forward_pointwise`): against the f64
    /// definition, with several column blocks, a tail after the last whole vector (h·w = 207),
    /// groups, channel counts that are not multiples of 4, bias and activation; and their input
    /// gradient (a pointwise forward too).
    #[test]
    fn pointwise_convolution_matches_the_definition() -> Result<()> {
        let dev = Device::Cpu;
        // 400 taps: blocks of ⌈65536 / 400⌉ → 192 columns, so two blocks of the 207.
        for (cin, cout, groups) in [(400, 6, 1), (40, 13, 1), (12, 10, 2)] {
            let spec = Conv2dSpec {
                groups,
                ..Default::default()
            };
            let x = Tensor::randn(0f32, 1.0, (2, cin, 9, 23), &dev)?;
            let w = Tensor::randn(0f32, 1.0, (cout, cin / groups, 1, 1), &dev)?;
            let g = check("test", &x, &w, &spec)?;
            assert!(g.is_pointwise());
            let xs = x.flatten_all()?.to_vec1::<f32>()?;
            let ws = w.flatten_all()?.to_vec1::<f32>()?;
            let bias: Vec<f32> = (0..cout).map(|i| i as f32 * 0.25 - 1.0).collect();
            let x64: Vec<f64> = xs.iter().map(|&v| v.into()).collect();
            let w64: Vec<f64> = ws.iter().map(|&v| v.into()).collect();
            let yd: Vec<f64> = direct(&g, &x64, &w64)
                .iter()
                .enumerate()
                .map(|(i, v)| Activation::Relu.apply(v + f64::from(bias[i / 207 % cout])))
                .collect();
            let scale = yd.iter().fold(1f64, |m, v| m.max(v.abs()));
            for level in Level::available() {
                let y = conv_engine::forward(level, &g, &xs, &ws, Some(&bias), Activation::Relu);
                let err = f32_err(&y, &yd);
                // f32 sums of ≤ 400 products of size ~1: 1e-5 of the largest value.
                assert!(
                    err <= 1e-5 * scale,
                    "{level:?} y {cin}->{cout}/{groups}: {err}"
                );
                // The input gradient (a pointwise forward of dy = y with transposed weights)
                // against its definition dx[n][ci][p] = Σ_co w[co][ci]·dy[n][co][p], co in
                // the group of ci.
                let dx = conv_engine::input_grad(level, &g, &y, &ws);
                let (cin_g, cout_g, hw) = (cin / groups, cout / groups, 207);
                let mut dx0 = vec![0f64; 2 * cin * hw];
                for (i, d) in dx0.iter_mut().enumerate() {
                    let (n, ci, p) = (i / (cin * hw), i / hw % cin, i % hw);
                    let gi = ci / cin_g;
                    for co in gi * cout_g..(gi + 1) * cout_g {
                        *d += w64[co * cin_g + ci % cin_g] * f64::from(y[(n * cout + co) * hw + p]);
                    }
                }
                let s = dx0.iter().fold(1f64, |m, v| m.max(v.abs()));
                let err = f32_err(&dx, &dx0);
                assert!(
                    err <= 1e-5 * s,
                    "{level:?} dx {cin}->{cout}/{groups}: {err}"
                );
            }
        }
        Ok(())
    }

    /// The weight gradient is the same bits whatever the thread count (1, 2, 3, 5 threads) and
    /// on repeated runs: its summation order depends on the shapes only.
    #[test]
    fn weight_gradient_is_bitwise_reproducible_across_thread_counts() -> Result<()> {
        let dev = Device::Cpu;
        // A row spans (64·98 source + 8·96 gradient)·4 B = 28 160 B, so chunks of
        // ⌊192 KiB / 28 160⌋ = 6 rows: 8 chunks of the 48 rows, all 8 partial sums; and the
        // 576 taps are split into 1 (one thread) to 3 (five threads) blocks.
        let spec = Conv2dSpec {
            padding: [1; 4],
            ..Default::default()
        };
        let x = Tensor::randn(0f32, 1.0, (2, 64, 48, 96), &dev)?;
        let w = Tensor::randn(0f32, 1.0, (8, 64, 3, 3), &dev)?;
        let g = check("test", &x, &w, &spec)?;
        let [oh, ow] = g.out_hw().unwrap();
        let xs = x.flatten_all()?.to_vec1::<f32>()?;
        let dy: Vec<f32> = (0..2 * 8 * oh * ow)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 25.0)
            .collect();
        // The definition's sums in f64 (the flattened-run path, another summation order).
        let x64: Vec<f64> = xs.iter().map(|&v| v.into()).collect();
        let dy64: Vec<f64> = dy.iter().map(|&v| v.into()).collect();
        let dw64 = conv_engine::weight_grad_flat(Level::Portable, &g, &x64, &dy64);
        for level in Level::available() {
            let run = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| conv_engine::weight_grad_rows(level, &g, &xs, &dy))
            };
            let first = run(1);
            let scale = dw64.iter().fold(1f64, |m, v| m.max(v.abs()));
            let err = f32_err(&first, &dw64);
            // f32 rounding of sums of 2·48·96 products of size ~1: 1e-5 of the largest value.
            assert!(err <= 1e-5 * scale, "{level:?}: {err} against f64");
            for threads in [2, 3, 5, 2] {
                let dw = run(threads);
                assert!(
                    dw.iter()
                        .zip(&first)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{level:?}: {threads} threads give other bits than 1"
                );
            }
        }
        Ok(())
    }

    /// Large inputs build each row task's band of the padded source in the task
    /// (`conv_engine::banded`): forward and input gradient against the definition, with
    /// stride 2 and asymmetric padding (zero insertion in the input gradient), dilation 2,
    /// groups of 4 input channels, output channels not a multiple of 4.
    #[test]
    fn banded_sources_match_the_definition() -> Result<()> {
        let dev = Device::Cpu;
        // 8 × (190 + pad) × 352 f32 ≥ 2 MiB: the banded path (asserted below).
        let (h, w) = (190, 345);
        for (stride, dilation, padding, groups, cout) in [
            (1, 1, [1, 1, 1, 1], 1, 9),
            (2, 1, [1, 2, 0, 2], 2, 8),
            (1, 2, [2, 2, 2, 2], 1, 8),
        ] {
            let spec = Conv2dSpec {
                stride: [stride; 2],
                dilation: [dilation; 2],
                padding,
                groups,
            };
            let x = Tensor::randn(0f32, 1.0, (1, 8, h, w), &dev)?;
            let wt = Tensor::randn(0f32, 1.0, (cout, 8 / groups, 3, 3), &dev)?;
            let g = check("test", &x, &wt, &spec)?;
            let [oh, ow] = g.out_hw().unwrap();
            let xs = x.flatten_all()?.to_vec1::<f32>()?;
            let ws = wt.flatten_all()?.to_vec1::<f32>()?;
            let dy: Vec<f32> = Tensor::randn(0f32, 1.0, (1, cout, oh, ow), &dev)?
                .flatten_all()?
                .to_vec1()?;
            let [x64, w64, dy64] =
                [&xs, &ws, &dy].map(|v| v.iter().map(|&a| f64::from(a)).collect::<Vec<_>>());
            let yd = direct(&g, &x64, &w64);
            let dxd = direct_input_grad(&g, &dy64, &w64);
            for (geom, what) in [(&g, "forward"), (&g.transposed(), "input gradient")] {
                let layout = conv_engine::layout_of(geom);
                assert!(
                    conv_engine::banded(geom, layout, 4),
                    "{what} {spec:?} not banded"
                );
            }
            for level in Level::available() {
                let y = conv_engine::forward(level, &g, &xs, &ws, None, Activation::None);
                let dx = conv_engine::input_grad(level, &g, &dy, &ws);
                // f32 sums of ≤ 72 products of size ~1 (random signs): 1e-4 absolute.
                for (got, want, what) in [(&y, &yd, "y"), (&dx, &dxd, "dx")] {
                    let err = f32_err(got, want);
                    assert!(err <= 1e-4, "{level:?} {what} {spec:?}: {err}");
                }
            }
        }
        Ok(())
    }

    /// The input gradient by its definition (f64): dx[n][c][iy][ix] = Σ w·dy over the outputs
    /// whose taps land on (iy, ix).
    fn direct_input_grad(g: &conv_engine::ConvGeom, dy: &[f64], w: &[f64]) -> Vec<f64> {
        let [oh, ow] = g.out_hw().unwrap();
        let (cin_g, cout_g) = (g.cin_g(), g.cout_g());
        let mut dx = vec![0f64; g.n * g.cin * g.h * g.w];
        for (n, co) in (0..g.n).flat_map(|n| (0..g.cout).map(move |c| (n, c))) {
            let gi = co / cout_g;
            for (oy, ox) in (0..oh).flat_map(|a| (0..ow).map(move |b| (a, b))) {
                let d = dy[((n * g.cout + co) * oh + oy) * ow + ox];
                for ci in 0..cin_g {
                    for (ky, kx) in (0..g.kh).flat_map(|a| (0..g.kw).map(move |b| (a, b))) {
                        let iy = (oy * g.stride[0] + ky * g.dilation[0]) as isize - g.pad[0];
                        let ix = (ox * g.stride[1] + kx * g.dilation[1]) as isize - g.pad[2];
                        if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize {
                            continue;
                        }
                        let c = gi * cin_g + ci;
                        dx[((n * g.cin + c) * g.h + iy as usize) * g.w + ix as usize] +=
                            w[((co * cin_g + ci) * g.kh + ky) * g.kw + kx] * d;
                    }
                }
            }
        }
        dx
    }

    /// The depthwise path (`conv_engine::forward_depthwise`: one padded plane at a time per
    /// task, row by row or flattened) against the definition, forward with bias and activation
    /// and the input gradient (zero insertion for stride 2), in f64 and at every f32 level:
    /// 3×3 and 5×5, strides 1, 2 and (2, 1), dilation 2, asymmetric (TF SAME) padding, narrow
    /// planes (flattened) and wide ones (row by row), channels not a multiple of the task chunk.
    #[test]
    fn depthwise_path_matches_the_definition() -> Result<()> {
        let dev = Device::Cpu;
        for (k, stride, dilation, padding, c, h, w) in [
            (3, [1, 1], [1, 1], [1, 1, 1, 1], 37, 9, 6),
            (5, [1, 1], [1, 1], [2, 2, 2, 2], 101, 11, 22),
            (5, [2, 2], [1, 1], [1, 2, 1, 2], 13, 18, 35),
            (3, [2, 2], [1, 1], [0, 1, 0, 1], 9, 16, 40),
            (3, [2, 1], [2, 2], [2, 2, 2, 2], 5, 13, 37),
            (3, [1, 1], [1, 1], [1, 1, 1, 1], 3, 40, 70),
        ] {
            let spec = Conv2dSpec {
                stride,
                dilation,
                padding,
                groups: c,
            };
            let x = Tensor::randn(0f64, 1.0, (2, c, h, w), &dev)?;
            let wt = Tensor::randn(0f64, 1.0, (c, 1, k, k), &dev)?;
            let g = check("test", &x, &wt, &spec)?;
            assert!(g.is_depthwise() && g.transposed().is_depthwise());
            let [oh, ow] = g.out_hw().unwrap();
            let xs = x.flatten_all()?.to_vec1::<f64>()?;
            let ws = wt.flatten_all()?.to_vec1::<f64>()?;
            let dy: Vec<f64> = (0..2 * c * oh * ow)
                .map(|i| ((i * 37 % 101) as f64 - 50.0) / 25.0)
                .collect();
            let bias: Vec<f64> = (0..c).map(|i| i as f64 * 0.05 - 0.4).collect();
            let leaky = Activation::LeakyRelu(0.1);
            let yd: Vec<f64> = direct(&g, &xs, &ws)
                .iter()
                .enumerate()
                .map(|(i, &v)| leaky.apply(v + bias[i / (oh * ow) % c]))
                .collect();
            let dxd = direct_input_grad(&g, &dy, &ws);
            let y = conv_engine::forward(Level::Portable, &g, &xs, &ws, Some(&bias), leaky);
            let dx = conv_engine::input_grad(Level::Portable, &g, &dy, &ws);
            for (got, want, what) in [(&y, &yd, "y"), (&dx, &dxd, "dx")] {
                let err = got
                    .iter()
                    .zip(want)
                    .fold(0f64, |m, (p, q)| m.max((p - q).abs()));
                // f64 sums of ≤ 25 products of size ~1, reordered.
                assert!(err < 1e-12, "f64 {what} k{k} {spec:?}: {err}");
            }
            let [x32, w32, dy32, b32] =
                [&xs, &ws, &dy, &bias].map(|v| v.iter().map(|&a| a as f32).collect::<Vec<_>>());
            for level in Level::available() {
                let y = conv_engine::forward(level, &g, &x32, &w32, Some(&b32), leaky);
                let dx = conv_engine::input_grad(level, &g, &dy32, &w32);
                // f32 sums of ≤ 25 products of size ~1 (random signs): 1e-4 absolute.
                for (got, want, what) in [(&y, &yd, "y"), (&dx, &dxd, "dx")] {
                    let err = f32_err(got, want);
                    assert!(err <= 1e-4, "{level:?} {what} k{k} {spec:?}: {err}");
                }
            }
        }
        Ok(())
    }

    /// Naive direct convolution (f64), the definition: y[n][co][oy][ox] = Σ w·x over the taps
    /// that land on input pixels.
    fn direct(g: &conv_engine::ConvGeom, x: &[f64], w: &[f64]) -> Vec<f64> {
        let [oh, ow] = g.out_hw().unwrap();
        let (cin_g, cout_g) = (g.cin_g(), g.cout_g());
        let mut y = vec![0.0; g.n * g.cout * oh * ow];
        for n in 0..g.n {
            for co in 0..g.cout {
                let gi = co / cout_g;
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut acc = 0.0;
                        for ci in 0..cin_g {
                            for ky in 0..g.kh {
                                for kx in 0..g.kw {
                                    let iy =
                                        (oy * g.stride[0] + ky * g.dilation[0]) as isize - g.pad[0];
                                    let ix =
                                        (ox * g.stride[1] + kx * g.dilation[1]) as isize - g.pad[2];
                                    if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize
                                    {
                                        continue;
                                    }
                                    let c = gi * cin_g + ci;
                                    acc += w[((co * cin_g + ci) * g.kh + ky) * g.kw + kx]
                                        * x[((n * g.cin + c) * g.h + iy as usize) * g.w
                                            + ix as usize];
                                }
                            }
                        }
                        y[((n * g.cout + co) * oh + oy) * ow + ox] = acc;
                    }
                }
            }
        }
        y
    }

    /// The flattened-row paths (narrow outputs: 1×1, 3×3, 5×5 at widths 1–9, groups, channel
    /// chunks) equal the
    /// row-by-row paths and the definition, forward and both gradients, at every level.
    #[test]
    fn flattened_rows_equal_row_by_row_and_the_definition() -> Result<()> {
        let dev = Device::Cpu;
        for (k, pad, cin, cout, groups, h, w) in [
            (1, 0, 24, 40, 1, 9, 4),
            // Enough work to split the output channels into chunks (12, 12, 12, 6).
            (1, 0, 256, 42, 1, 9, 4),
            (3, 1, 12, 9, 1, 17, 8),
            (3, 1, 8, 6, 2, 5, 1),
            (5, 2, 6, 13, 1, 11, 6),
            (3, 0, 5, 7, 1, 8, 9),
        ] {
            let spec = Conv2dSpec {
                padding: [pad; 4],
                groups,
                ..Default::default()
            };
            let x = Tensor::randn(0f64, 1.0, (2, cin, h, w), &dev)?;
            let wt = Tensor::randn(0f64, 1.0, (cout, cin / groups, k, k), &dev)?;
            let g = check("test", &x, &wt, &spec)?;
            let [oh, ow] = g.out_hw().unwrap();
            assert!(conv_engine::flat_rows(&g, ow, oh), "{k} {w}: not flat");
            let xs = x.flatten_all()?.to_vec1::<f64>()?;
            let ws = wt.flatten_all()?.to_vec1::<f64>()?;
            let dy: Vec<f64> = (0..2 * cout * oh * ow)
                .map(|i| ((i * 37 % 101) as f64 - 50.0) / 25.0)
                .collect();
            let yd = direct(&g, &xs, &ws);
            let lv = Level::Portable;
            let act = Activation::None;
            let flat = conv_engine::RowLayout::Flat(oh.min(3));
            let yf = conv_engine::forward_with(lv, &g, &xs, &ws, None, act, flat);
            let rows = conv_engine::RowLayout::Rows;
            let yr = conv_engine::forward_with(lv, &g, &xs, &ws, None, act, rows);
            // Bias and activation through both epilogues.
            let bias: Vec<f64> = (0..cout).map(|c| c as f64 * 0.1 - 0.3).collect();
            let leaky = Activation::LeakyRelu(0.1);
            let ydb: Vec<f64> = yd
                .iter()
                .enumerate()
                .map(|(i, &v)| leaky.apply(v + bias[i / (oh * ow) % cout]))
                .collect();
            for layout in [flat, rows] {
                let y = conv_engine::forward_with(lv, &g, &xs, &ws, Some(&bias), leaky, layout);
                let err = y
                    .iter()
                    .zip(&ydb)
                    .fold(0f64, |m, (p, q)| m.max((p - q).abs()));
                assert!(err < 1e-10, "{layout:?} bias+act k{k} w{w}: {err}");
            }
            let dwf = conv_engine::weight_grad_flat(lv, &g, &xs, &dy);
            let dwr = conv_engine::weight_grad_rows(lv, &g, &xs, &dy);
            for (name, a, b) in [
                ("y flat", &yf, &yd),
                ("y rows", &yr, &yd),
                ("dw", &dwf, &dwr),
            ] {
                let err = a.iter().zip(b).fold(0f64, |m, (p, q)| m.max((p - q).abs()));
                // f64 sums of ≤ 2·17·8·150 terms of size ~1, reordered.
                assert!(err < 1e-10, "{name} k{k} w{w}: {err}");
            }
            // f32 SIMD levels against the f64 rows path.
            let x32: Vec<f32> = xs.iter().map(|&v| v as f32).collect();
            let w32: Vec<f32> = ws.iter().map(|&v| v as f32).collect();
            let dy32: Vec<f32> = dy.iter().map(|&v| v as f32).collect();
            for level in Level::available() {
                let y = conv_engine::forward(level, &g, &x32, &w32, None, act);
                let dw = conv_engine::weight_grad(level, &g, &x32, &dy32);
                let dx = conv_engine::input_grad(level, &g, &dy32, &w32);
                let dx0 = conv_engine::input_grad(Level::Portable, &g, &dy, &ws);
                for (name, a, b) in [("y", &y, &yd), ("dw", &dw, &dwr), ("dx", &dx, &dx0)] {
                    let scale = b.iter().fold(1f64, |m, v| m.max(v.abs()));
                    let err = f32_err(a, b);
                    // f32 rounding of sums of ≤ 2·17·8·150 products: 1e-5 of the largest value.
                    assert!(err <= 1e-5 * scale, "{level:?} {name} k{k} w{w}: {err}");
                }
            }
        }
        Ok(())
    }
}
