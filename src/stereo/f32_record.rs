//! Which f32 runtime is faster for a model on a CPU class, as measured
//! and recorded in the repository (`model/results/f32_runtimes.json`,
//! written from `examples/backend_gate.rs` run at precision f32: both
//! runtimes alternating in one process on the same frames), compiled in.
//! `--backend auto` reads it on CPUs without bf16 hardware: a CPU class
//! or a model with no record gets ONNX Runtime fp32, and says so.

use std::sync::OnceLock;

use serde::Deserialize;

use super::cpu::CpuClass;

/// One measurement: a model's median model time per frame on both
/// runtimes at f32, on one CPU of a class.
#[derive(Clone, Debug, Deserialize)]
pub struct F32Timing {
    pub cpu_class: CpuClass,
    /// The CPU's model name and cores, as measured.
    pub cpu: String,
    /// The model asked for (file name).
    pub model: String,
    /// The file OpenVINO ran (the model's variant, or the model).
    pub openvino_file: String,
    pub frames: usize,
    pub ort_fp32_median_s: f64,
    pub openvino_f32_median_s: f64,
    /// The commit, date and command of the measurement.
    pub measured: String,
}

impl F32Timing {
    /// OpenVINO's model time over ONNX Runtime's.
    pub fn openvino_ratio(&self) -> f64 {
        self.openvino_f32_median_s / self.ort_fp32_median_s
    }

    /// One line for logs and `/v1/model`.
    pub fn summary(&self) -> String {
        format!(
            "recorded on {} ({} frames): OpenVINO f32 {:.2} s, ONNX Runtime fp32 {:.2} s a frame",
            self.cpu, self.frames, self.openvino_f32_median_s, self.ort_fp32_median_s
        )
    }
}

#[derive(Deserialize)]
struct Records {
    records: Vec<F32Timing>,
}

/// Every recorded measurement.
pub fn records() -> &'static [F32Timing] {
    static RECORDS: OnceLock<Vec<F32Timing>> = OnceLock::new();
    RECORDS.get_or_init(|| {
        // A malformed file fails the unit test below, not a server.
        serde_json::from_str::<Records>(include_str!("../../model/results/f32_runtimes.json"))
            .map(|r| r.records)
            .unwrap_or_default()
    })
}

/// The measurement of `model` (file name) on a CPU of `class`, if any.
pub fn timing(class: CpuClass, model: &str) -> Option<&'static F32Timing> {
    records()
        .iter()
        .find(|r| r.cpu_class == class && r.model == model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_record_parses_and_is_plausible() {
        let text = include_str!("../../model/results/f32_runtimes.json");
        let parsed: Records = serde_json::from_str(text).expect("f32_runtimes.json parses");
        assert!(!parsed.records.is_empty());
        for r in &parsed.records {
            assert!(r.frames > 0 && r.ort_fp32_median_s > 0.0 && r.openvino_f32_median_s > 0.0);
            assert_ne!(r.cpu_class, CpuClass::Bf16, "bf16 CPUs run OpenVINO bf16");
        }
        assert_eq!(records().len(), parsed.records.len());
        let first = &parsed.records[0];
        assert!(timing(first.cpu_class, &first.model).is_some());
        assert!(timing(first.cpu_class, "no-such-model.onnx").is_none());
    }
}
