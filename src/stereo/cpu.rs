//! What the CPU offers the stereo runtimes: the class that decides which
//! runtime and precision run fastest (bf16 hardware, AVX-512, AVX2 with
//! FMA, or older), read once from /proc/cpuinfo.

use std::sync::OnceLock;

/// The CPU's class, by the widest arithmetic the runtimes use on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CpuClass {
    /// AMX or AVX-512 BF16: bf16 computed natively.
    Bf16,
    /// AVX-512 F without bf16.
    Avx512,
    /// AVX2 and FMA, no AVX-512.
    Avx2Fma,
    /// None of the above (or /proc/cpuinfo unreadable).
    Baseline,
}

impl CpuClass {
    /// The class of a CPU with these /proc/cpuinfo flags.
    pub fn from_flags<'a>(flags: impl IntoIterator<Item = &'a str>) -> Self {
        let (mut bf16, mut avx512, mut avx2, mut fma) = (false, false, false, false);
        for f in flags {
            match f {
                "amx_bf16" | "avx512_bf16" => bf16 = true,
                "avx512f" => avx512 = true,
                "avx2" => avx2 = true,
                "fma" => fma = true,
                _ => {}
            }
        }
        if bf16 {
            CpuClass::Bf16
        } else if avx512 {
            CpuClass::Avx512
        } else if avx2 && fma {
            CpuClass::Avx2Fma
        } else {
            CpuClass::Baseline
        }
    }

    /// This machine's class.
    pub fn detect() -> Self {
        this_cpu().class
    }

    pub fn label(self) -> &'static str {
        match self {
            CpuClass::Bf16 => "bf16 (AMX or AVX-512 BF16)",
            CpuClass::Avx512 => "AVX-512 without bf16",
            CpuClass::Avx2Fma => "AVX2 + FMA, no AVX-512",
            CpuClass::Baseline => "no AVX2 + FMA",
        }
    }
}

/// This machine's CPU: its model name and class.
#[derive(Clone, Debug)]
pub(crate) struct ThisCpu {
    pub model_name: String,
    pub class: CpuClass,
}

/// Reads /proc/cpuinfo once (the first processor's lines).
pub(crate) fn this_cpu() -> &'static ThisCpu {
    static CPU: OnceLock<ThisCpu> = OnceLock::new();
    CPU.get_or_init(|| {
        let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |key: &str| {
            info.lines()
                .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        };
        let flags = field("flags").unwrap_or_default();
        ThisCpu {
            model_name: field("model name").unwrap_or_else(|| "unknown CPU".into()),
            class: CpuClass::from_flags(flags.split_whitespace()),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_from_flags() {
        let class = |s: &str| CpuClass::from_flags(s.split_whitespace());
        assert_eq!(class("sse2 avx avx2 fma"), CpuClass::Avx2Fma);
        assert_eq!(class("avx2"), CpuClass::Baseline, "AVX2 without FMA");
        assert_eq!(class("avx2 fma avx512f"), CpuClass::Avx512);
        assert_eq!(class("avx2 fma avx512f avx512_bf16"), CpuClass::Bf16);
        assert_eq!(class("avx2 fma amx_bf16 amx_tile"), CpuClass::Bf16);
        assert_eq!(class(""), CpuClass::Baseline);
    }
}
