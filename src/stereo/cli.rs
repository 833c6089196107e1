//! `plpp estimate`: one stereo pair -> a depth map file.

use std::path::PathBuf;

use clap::Args;

use super::{resolve_model_path, BackendFlags, StereoPair};
use crate::error::Result;
use crate::rgb::RgbImage;

/// Estimate depth from a rectified stereo pair with the stereo model.
#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// Left (camera 2) image, PNG or JPEG.
    #[arg(long)]
    pub left: PathBuf,
    /// Right (camera 3) image, same size as the left.
    #[arg(long)]
    pub right: PathBuf,
    /// KITTI object-format calibration file (P2 and P3 give focal length and baseline).
    #[arg(long)]
    pub calib: PathBuf,
    /// Output depth map: `.png` (KITTI 16-bit, depth*256) or `.npy` (float32 metres).
    #[arg(long)]
    pub out: PathBuf,
    /// ONNX model with the plpp contract [default: models/psmnet_kitti2015.onnx of this checkout].
    #[arg(long, env = "PLPP_MODEL")]
    pub model: Option<PathBuf>,
    #[command(flatten)]
    pub stereo: BackendFlags,
}

impl EstimateArgs {
    pub fn run(&self) -> Result<()> {
        let calib = crate::kitti::read_object_calib(&self.calib)?;
        let left = RgbImage::read(&self.left)?;
        let right = RgbImage::read(&self.right)?;
        let mut model = self.stereo.load(&resolve_model_path(self.model.clone()))?;
        let t0 = std::time::Instant::now();
        let pair = StereoPair {
            left: &left,
            right: &right,
            fb: calib.fb() as f32,
        };
        let depth = model.infer(&[pair])?.remove(0);
        let seconds = t0.elapsed().as_secs_f64();
        let b = model.backend();
        tracing::info!(
            seconds,
            model = %model.info().name,
            backend = %b.backend,
            precision = %b.precision,
            "estimated {}x{}",
            depth.width,
            depth.height
        );
        // What produced the map, for whoever reads the run's output: the
        // model time depends on the runtime and the CPU above all.
        println!(
            "model: {seconds:.2} s for {}x{} on {} {} ({})",
            depth.width, depth.height, b.backend, b.precision, b.backend_reason
        );
        depth.write(&self.out)
    }
}
