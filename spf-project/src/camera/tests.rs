use proptest::prelude::*;
use spf_types::{CameraInfo, DistortionModel};

use super::*;

fn info(model: DistortionModel, d: Vec<f64>) -> CameraInfo {
    CameraInfo::new("cam", 720, 540, model, [351.37, 349.14, 356.82, 262.61], d)
}

/// The four models with the coefficients of `tests/fixtures/make_opencv_projections.py`.
fn cameras() -> Vec<Camera> {
    [
        (DistortionModel::Other(String::new()), vec![]),
        (
            DistortionModel::PlumbBob,
            vec![-0.2831, 0.0742, 0.00113, -0.00085, -0.0094],
        ),
        (
            DistortionModel::RationalPolynomial,
            vec![
                0.412, -0.0831, 0.00087, -0.00052, 0.0113, 0.7346, -0.0412, 0.0061,
            ],
        ),
        (
            DistortionModel::Equidistant,
            vec![-0.01274, 0.00415, -0.00291, 0.00047],
        ),
    ]
    .into_iter()
    .map(|(m, d)| camera_from_info(&info(m, d)).expect("valid camera"))
    .collect()
}

#[test]
fn invalid_camera_info_is_a_typed_error() {
    let mut bad = info(DistortionModel::PlumbBob, vec![0.0; 5]);
    bad.k[0] = -1.0;
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::InvalidFocalLength { fx, .. }) if fx == -1.0
    ));
    let mut bad = info(DistortionModel::PlumbBob, vec![0.0; 5]);
    bad.k[5] = f64::NAN;
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::NonFiniteParameter { .. })
    ));
    let bad = info(
        DistortionModel::PlumbBob,
        vec![0.0, 0.1, f64::INFINITY, 0.0, 0.0],
    );
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::NonFiniteParameter { name, .. }) if name == "d[2]"
    ));
    for (model, n, expected) in [
        (DistortionModel::PlumbBob, 4, 5),
        (DistortionModel::RationalPolynomial, 5, 8),
        (DistortionModel::Equidistant, 5, 4),
    ] {
        let err = camera_from_info(&info(model, vec![0.0; n])).unwrap_err();
        assert_eq!(
            err,
            ProjectError::CoefficientCount {
                model: err_model(&err),
                expected,
                got: n
            }
        );
    }
    let bad = info(DistortionModel::Other("fov".into()), vec![0.9]);
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::UnsupportedModel { .. })
    ));
    let mut bad = info(DistortionModel::PlumbBob, vec![0.0; 5]);
    bad.k[1] = 0.5;
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::UnsupportedSkew { .. })
    ));
    let mut bad = info(DistortionModel::PlumbBob, vec![0.0; 5]);
    bad.width = 0;
    assert!(matches!(
        camera_from_info(&bad),
        Err(ProjectError::EmptyImage { .. })
    ));
    let msg = ProjectError::InvalidFocalLength { fx: -1.0, fy: 2.0 }.to_string();
    assert!(msg.contains("-1") && msg == msg.to_lowercase());
}

fn err_model(e: &ProjectError) -> String {
    match e {
        ProjectError::CoefficientCount { model, .. } => model.clone(),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn roi_and_binning_adjust_intrinsics_as_image_geometry() {
    let mut i = info(DistortionModel::PlumbBob, vec![0.0; 5]);
    i.roi = [100, 40, 400, 300];
    i.binning_x = 2;
    i.binning_y = 2;
    let cam = camera_from_info(&i).unwrap();
    let k = cam.intrinsics();
    // (cx − x_offset) / binning, fx / binning, size = roi / binning.
    assert_eq!((k.width, k.height), (200, 150));
    assert!((k.cx - (356.82 - 100.0) / 2.0).abs() < 1e-12);
    assert!((k.cy - (262.61 - 40.0) / 2.0).abs() < 1e-12);
    assert!((k.fx - 351.37 / 2.0).abs() < 1e-12);
    i.roi = [500, 0, 400, 300];
    assert!(matches!(
        camera_from_info(&i),
        Err(ProjectError::InvalidRoi { .. })
    ));
}

#[test]
fn pixel_of_rounds_to_the_nearest_centre() {
    let k = Intrinsics::new(100.0, 100.0, 50.0, 40.0, 4, 3).unwrap();
    assert_eq!(k.pixel_of([0.0, 0.0]), Some((0, 0)));
    assert_eq!(k.pixel_of([-0.5, -0.5]), Some((0, 0)));
    assert_eq!(k.pixel_of([-0.51, 0.0]), None);
    assert_eq!(k.pixel_of([3.49, 2.49]), Some((2, 3)));
    assert_eq!(k.pixel_of([3.5, 0.0]), None);
    assert_eq!(k.pixel_of([f64::NAN, 0.0]), None);
}

#[test]
fn rejects_are_values() {
    for cam in cameras() {
        assert_eq!(
            cam.project_local([0.0, f64::NAN, 1.0]),
            Err(ProjectionReject::NonFinite)
        );
        assert_eq!(
            cam.project_local([0.0, 0.0, -1.0]),
            Err(ProjectionReject::BehindCamera)
        );
        // 75° off-axis to the right: outside the 720 px image for every model here (pinhole:
        // 351.37 · tan 75° = 1311 px from the centre; equidistant: ≈ 351 · 1.29 = 453 px;
        // plumb_bob: r² = 13.9 is beyond its fold at r² ≈ 3.03).
        let p = [75f64.to_radians().sin(), 0.0, 75f64.to_radians().cos()];
        assert!(matches!(
            cam.project_local(p),
            Err(ProjectionReject::OutsideImage | ProjectionReject::BeyondDistortionDomain)
        ));
        assert_eq!(
            cam.unproject([f64::NAN, 3.0]),
            Err(ProjectionReject::NonFinite)
        );
    }
}

#[test]
fn plumb_bob_domain_ends_where_radial_map_folds() {
    let cams = cameras();
    let Camera::PlumbBob(m) = &cams[1] else {
        panic!()
    };
    // d/dr [r (1 + k1 r² + k2 r⁴ + k3 r⁶)] = 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶; with the fixture's
    // k1 = −0.2831, k2 = 0.0742, k3 = −0.0094 its first root is r² ≈ 3.03 (numpy.roots).
    let r2 = m.max_radius_squared();
    let h =
        |r2: f64| 1.0 + 3.0 * -0.2831 * r2 + 5.0 * 0.0742 * r2 * r2 + 7.0 * -0.0094 * r2.powi(3);
    assert!(h(r2) > 0.0 && h(r2 + 0.01) < 0.0, "r2_max = {r2}");
    // A point just beyond projects to nothing rather than folding back into the image.
    let r = r2.sqrt() * 1.05;
    assert_eq!(
        m.project_local([r, 0.0, 1.0]),
        Err(ProjectionReject::BeyondDistortionDomain)
    );
}

#[test]
fn equidistant_sees_beyond_90_degrees() {
    // A 200° fisheye: f = 100 px on a 720×720 image; θ = 100° maps to θ_d · f = 174.5 px.
    let k = Intrinsics::new(100.0, 100.0, 360.0, 360.0, 720, 720).unwrap();
    let cam = Equidistant::new(k, [0.0; 4]);
    assert_eq!(cam.max_angle_rad(), std::f64::consts::PI);
    let theta = 100f64.to_radians();
    let p = [theta.sin() * 2.0, 0.0, theta.cos() * 2.0]; // z < 0: behind the image plane
    let uv = cam.project_local(p).unwrap();
    assert!((uv[0] - (360.0 + 100.0 * theta)).abs() < 1e-9);
    assert!((uv[1] - 360.0).abs() < 1e-12);
    let ray = cam.unproject(uv).unwrap();
    for i in 0..3 {
        assert!((ray[i] - p[i] / 2.0).abs() < 1e-12);
    }
    // Straight behind: no direction.
    assert_eq!(
        cam.project_local([0.0, 0.0, -1.0]),
        Err(ProjectionReject::BehindCamera)
    );
}

#[test]
fn equidistant_fov_ends_where_theta_d_stops_increasing() {
    // θ_d = θ (1 − 0.1 θ²): dθ_d/dθ = 1 − 0.3 θ² vanishes at θ = √(1/0.3) = 1.8257 rad.
    let k = Intrinsics::new(100.0, 100.0, 360.0, 360.0, 720, 720).unwrap();
    let cam = Equidistant::new(k, [-0.1, 0.0, 0.0, 0.0]);
    assert!((cam.max_angle_rad() - (1.0f64 / 0.3).sqrt()).abs() < 2e-4);
    let theta = 1.9f64;
    assert_eq!(
        cam.project_local([theta.sin(), 0.0, theta.cos()]),
        Err(ProjectionReject::BehindCamera)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// project(unproject(px)) = px over the whole image, for every model.
    #[test]
    fn project_unproject_round_trip(u in -0.5f64..719.49, v in -0.5f64..539.49) {
        for cam in cameras() {
            match cam.unproject([u, v]) {
                Ok(ray) => {
                    let n = ray.iter().map(|x| x * x).sum::<f64>().sqrt();
                    prop_assert!((n - 1.0).abs() < 1e-12);
                    let back = cam.project_local([ray[0] * 3.0, ray[1] * 3.0, ray[2] * 3.0]);
                    let back = back.map_err(|e| TestCaseError::fail(format!("{cam:?}: {e:?}")))?;
                    prop_assert!((back[0] - u).abs() < 1e-7 && (back[1] - v).abs() < 1e-7,
                        "{:?} -> {:?}", [u, v], back);
                }
                // Only the strongly distorted perspective models may lack rays in the corners.
                Err(e) => prop_assert!(
                    !matches!(cam, Camera::Pinhole(_) | Camera::Equidistant(_)),
                    "{e:?} at {:?}", [u, v]
                ),
            }
        }
    }

    /// unproject(project(p)) is the direction of p.
    #[test]
    fn unproject_project_round_trip(
        theta in 0.0f64..0.9, phi in -3.2f64..3.2, range in 0.2f64..30.0
    ) {
        for cam in cameras() {
            let d = [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()];
            let Ok(uv) = cam.project_local([d[0] * range, d[1] * range, d[2] * range]) else {
                continue;
            };
            let ray = cam.unproject(uv).unwrap();
            for i in 0..3 {
                prop_assert!((ray[i] - d[i]).abs() < 1e-9);
            }
        }
    }
}
