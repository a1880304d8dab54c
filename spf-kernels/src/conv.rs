//! 2-D convolution (dense, grouped, depthwise) as a candle `CustomOp2` with kernel backward
//! passes, and the fused conv + bias + activation inference op.

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

use crate::conv_engine::{self, Activation, ConvGeom};
use crate::error::{KernelError, Result};
use crate::float::Float;
use crate::simd::Level;
use crate::util::{PairKernel, dims4, run_pair, same_dtype};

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
            same_dtype("conv2d_bias_act", x, b)?;
            if b.dims() != [g.cout] {
                return Err(KernelError::Shape {
                    op: "conv2d_bias_act",
                    what: "bias",
                    got: b.dims().to_vec(),
                    expected: format!("[{}]", g.cout),
                });
            }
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
        let grad = grad.contiguous()?;
        let (x, w) = (x.contiguous()?, w.contiguous()?);
        let dx = grad.apply_op2_no_bwd(
            &w,
            &ConvInputGrad {
                spec: self.spec,
                x_dims: x.dims4()?.into(),
                level: self.level,
            },
        )?;
        let dw = x.apply_op2_no_bwd(
            &grad,
            &ConvWeightGrad {
                spec: self.spec,
                w_dims: w.dims4()?.into(),
                level: self.level,
            },
        )?;
        Ok((Some(dx), Some(dw)))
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
}
