//! Parity with OpenCV: every expected pixel comes from `tests/fixtures/opencv_projections.json`,
//! written by `tests/fixtures/make_opencv_projections.py` (`cv2.projectPoints` for pinhole,
//! plumb_bob and rational_polynomial, `cv2.fisheye.projectPoints` for equidistant).

use serde::Deserialize;
use spf_project::{CameraModel, ProjectionReject, camera_from_info};
use spf_types::{CameraInfo, DistortionModel};

#[derive(Deserialize)]
struct Fixture {
    width: u32,
    height: u32,
    k: Vec<f64>,
    models: Vec<ModelCase>,
}

#[derive(Deserialize)]
struct ModelCase {
    distortion_model: String,
    d: Vec<f64>,
    points_cam_m: Vec<[f64; 3]>,
    pixels_uv: Vec<[f64; 2]>,
    inside_image: Vec<bool>,
}

fn fixture() -> Fixture {
    let text = include_str!("fixtures/opencv_projections.json");
    serde_json::from_str(text).expect("fixture parses")
}

fn info(f: &Fixture, case: &ModelCase) -> CameraInfo {
    let model = if case.distortion_model == "pinhole" {
        DistortionModel::Other(String::new())
    } else {
        DistortionModel::from_ros_name(&case.distortion_model)
    };
    let k: [f64; 9] = f.k.clone().try_into().expect("9 entries");
    // The fixture's K as it is (any skew); R, P, binning and ROI are not used here.
    CameraInfo {
        k,
        ..CameraInfo::new(
            "cam",
            f.width,
            f.height,
            model,
            [k[0], k[4], k[2], k[5]],
            case.d.clone(),
        )
    }
}

#[test]
fn projections_match_opencv_to_1e_6_px() {
    let f = fixture();
    assert_eq!(f.models.len(), 4);
    for case in &f.models {
        let cam = camera_from_info(&info(&f, case)).expect("valid camera");
        let mut inside = 0;
        let mut worst = 0.0f64;
        for ((p, uv), &is_inside) in case
            .points_cam_m
            .iter()
            .zip(&case.pixels_uv)
            .zip(&case.inside_image)
        {
            let got = cam.project_local(*p);
            if is_inside {
                inside += 1;
                let got =
                    got.unwrap_or_else(|e| panic!("{}: {p:?} -> {e:?}", case.distortion_model));
                let err = (got[0] - uv[0]).abs().max((got[1] - uv[1]).abs());
                worst = worst.max(err);
            } else {
                assert_eq!(got, Err(ProjectionReject::OutsideImage), "{p:?}");
            }
        }
        eprintln!(
            "{}: {inside} points, worst |Δ| = {worst:.2e} px",
            case.distortion_model
        );
        assert!(
            inside >= 50,
            "{}: only {inside} points inside",
            case.distortion_model
        );
        assert!(
            worst <= 1e-6,
            "{}: worst error {worst:e} px",
            case.distortion_model
        );
    }
}

#[test]
fn unprojection_of_opencv_pixels_recovers_the_directions() {
    let f = fixture();
    for case in &f.models {
        let cam = camera_from_info(&info(&f, case)).expect("valid camera");
        for ((p, uv), _) in case
            .points_cam_m
            .iter()
            .zip(&case.pixels_uv)
            .zip(&case.inside_image)
            .filter(|(_, inside)| **inside)
        {
            let ray = cam.unproject(*uv).expect("ray");
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            // 1e-6 px of fixture rounding over ≥ 170 px/rad focal length: ≤ 1e-8 rad.
            for i in 0..3 {
                assert!(
                    (ray[i] - p[i] / n).abs() < 1e-8,
                    "{}: {uv:?}",
                    case.distortion_model
                );
            }
        }
    }
}
