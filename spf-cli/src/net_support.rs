//! A trained SPF U-Net as the online filter's [`SupportNet`]: inputs resampled to the model's
//! frame size (RGB box-averaged, LiDAR nearest return per block, as in training), outputs
//! brought back to the camera's resolution by nearest-neighbour lookup, so the filter keeps
//! one output point per LiDAR pixel of the full-resolution image.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use spf_fuse::{FuseError, NetInput, NetOutput, SupportNet};
use spf_net::Device;
use spf_net::checkpoint::{LoadedModel, Weights, load_model};
use spf_net::data::resample_inputs;
use spf_net::reference::{pixel_rays, ray_down_cosines};
use spf_types::{CameraInfo, Image};

/// A loaded model with its device.
#[derive(Debug)]
pub struct SpfNetSupport {
    model: LoadedModel,
    device: Device,
    /// The pixel rays at the model's size for the last camera (what a reference-plane head needs).
    rays: Option<(CameraInfo, Arc<Vec<f32>>)>,
}

impl SpfNetSupport {
    /// Load the best (or last) weights of the model folder `dir`.
    pub fn load(dir: &Path, weights: Weights, device: Device) -> anyhow::Result<Self> {
        let model = load_model(dir, weights, &device)
            .with_context(|| format!("loading the model in {}", dir.display()))?;
        Ok(SpfNetSupport {
            model,
            device,
            rays: None,
        })
    }

    /// The model.
    pub fn model(&self) -> &LoadedModel {
        &self.model
    }
}

impl SupportNet for SpfNetSupport {
    fn infer(&mut self, input: &NetInput<'_>) -> spf_fuse::Result<NetOutput> {
        let (w_in, h_in) = (input.rgb.width as usize, input.rgb.height as usize);
        let size = self.model.config.model.image_size;
        let wrap = |e: spf_net::NetError| FuseError::net(input.stamp, e);
        let (rgb, lidar, centre) = resample_inputs(
            &input.rgb.data,
            &input.lidar_range_m.data,
            [h_in, w_in],
            size,
        )
        .map_err(wrap)?;
        // Geometry (a reference-plane head, the geometry input): each pixel's ray (per camera)
        // against the frame's gravity.
        let cos = if self.model.config.model.needs_geometry() {
            let rays = match &self.rays {
                Some((info, rays)) if info.same_camera(input.camera_info) => rays.clone(),
                _ => {
                    let rays = pixel_rays(input.camera_info, &centre).map_err(wrap)?;
                    self.rays = Some((input.camera_info.clone(), rays.clone()));
                    rays
                }
            };
            let down = input.down_camera.ok_or_else(|| {
                wrap(spf_net::NetError::BadConfig {
                    field: "down_camera".into(),
                    reason: "the model needs the direction of gravity (the odometry frame's \
                             attitude)"
                        .into(),
                })
            })?;
            Some(ray_down_cosines(&rays, down))
        } else {
            None
        };
        let p = self
            .model
            .net
            .predict_geo(&rgb, &lidar, cos.as_deref(), size, &self.device)
            .map_err(wrap)?;
        let [h, w] = size;
        let rows: Vec<usize> = (0..h_in).map(|r| (r * h / h_in).min(h - 1)).collect();
        let cols: Vec<usize> = (0..w_in).map(|c| (c * w / w_in).min(w - 1)).collect();
        let up = |v: &[f32]| -> Vec<f32> {
            let mut out = Vec::with_capacity(h_in * w_in);
            for &r in &rows {
                out.extend(cols.iter().map(|&c| v[r * w + c]));
            }
            out
        };
        let like = |data: Vec<f32>| Image {
            data,
            ..input.lidar_range_m.clone()
        };
        Ok(NetOutput {
            range_m: like(up(&p.range_m)),
            support_probability: like(up(&p.support_probability)),
            range_std_m: None,
        })
    }
}
