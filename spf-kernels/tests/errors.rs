//! Bad input gives a typed `KernelError` (and a candle error where the op runs inside candle),
//! never a panic.

mod common;

use candle_core::{DType, Device, Tensor};
use common::rand_t;
use spf_kernels::{Conv2dSpec, KernelError, conv2d, max_pool2d, resize_bilinear, resize_nearest};

#[test]
fn conv_shape_mismatches_are_typed_errors() {
    let x = rand_t(&[1, 4, 6, 6], 1);
    // weight expects 3 input channels, x has 4
    let w = rand_t(&[2, 3, 3, 3], 2);
    let e = conv2d(&x, &w, &Conv2dSpec::default()).unwrap_err();
    assert!(
        matches!(e, KernelError::Shape { what: "weight", .. }),
        "{e}"
    );
    // groups that do not divide the channels
    let w = rand_t(&[3, 2, 3, 3], 2);
    let spec = Conv2dSpec {
        groups: 2,
        ..Default::default()
    };
    let e = conv2d(&x, &w, &spec).unwrap_err();
    assert!(
        matches!(
            e,
            KernelError::Param {
                param: "groups",
                ..
            }
        ),
        "{e}"
    );
    // kernel larger than the padded input
    let w = rand_t(&[2, 4, 7, 7], 2);
    let e = conv2d(&x, &w, &Conv2dSpec::default()).unwrap_err();
    assert!(matches!(e, KernelError::Shape { what: "input", .. }), "{e}");
    // rank 3 input
    let e = conv2d(&x.squeeze(0).unwrap(), &w, &Conv2dSpec::default()).unwrap_err();
    assert!(matches!(e, KernelError::Shape { .. }), "{e}");
    // stride 0
    let w = rand_t(&[2, 4, 3, 3], 2);
    let spec = Conv2dSpec {
        stride: [0, 1],
        ..Default::default()
    };
    assert!(matches!(
        conv2d(&x, &w, &spec),
        Err(KernelError::Param { .. })
    ));
    // mixed dtypes
    let e = conv2d(&x.to_dtype(DType::F32).unwrap(), &w, &Conv2dSpec::default()).unwrap_err();
    assert!(matches!(e, KernelError::DType { .. }), "{e}");
    // unsupported dtype
    let xi = Tensor::zeros((1, 4, 6, 6), DType::U32, &Device::Cpu).unwrap();
    assert!(matches!(
        conv2d(&xi, &w, &Conv2dSpec::default()),
        Err(KernelError::DType { .. })
    ));
}

#[test]
fn errors_convert_to_candle_errors() {
    let x = rand_t(&[1, 4, 6, 6], 1);
    let w = rand_t(&[2, 3, 3, 3], 2);
    let e: candle_core::Error = conv2d(&x, &w, &Conv2dSpec::default()).unwrap_err().into();
    assert!(
        e.to_string().contains("weight has shape [2, 3, 3, 3]"),
        "{e}"
    );
}

#[test]
fn resize_and_pool_errors() {
    let x = rand_t(&[1, 2, 4, 4], 1);
    assert!(matches!(
        resize_nearest(&x, 0, 3),
        Err(KernelError::Param { .. })
    ));
    assert!(matches!(
        resize_bilinear(&x, 3, 0, true),
        Err(KernelError::Param { .. })
    ));
    assert!(matches!(
        max_pool2d(&x, [5, 5], [1, 1], [0, 0]),
        Err(KernelError::Shape { .. })
    ));
    assert!(matches!(
        max_pool2d(&x, [2, 2], [0, 2], [0, 0]),
        Err(KernelError::Param { .. })
    ));
    assert!(matches!(
        max_pool2d(&x, [2, 2], [2, 2], [2, 2]),
        Err(KernelError::Param { .. })
    ));
}

#[test]
fn non_contiguous_inputs_are_made_contiguous() {
    // x transposed in H/W is not contiguous; result must equal the contiguous copy's.
    let x = rand_t(&[1, 2, 5, 7], 1).transpose(2, 3).unwrap();
    let w = rand_t(&[3, 2, 3, 3], 2);
    let spec = Conv2dSpec::padded(1);
    let a = conv2d(&x, &w, &spec).unwrap();
    let b = conv2d(&x.contiguous().unwrap(), &w, &spec).unwrap();
    assert_eq!(common::flat(&a), common::flat(&b));
}
