//! A seeded pseudo-random generator for the GDC tests: deterministic and
//! dependency-free, so test inputs are the same on every machine.

pub(super) struct Lcg(u64);

impl Lcg {
    pub(super) fn new(seed: u64) -> Self {
        Lcg(seed)
    }

    fn step(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0
    }

    /// Uniform in [0, 1) from the top 31 bits.
    pub(super) fn f32(&mut self) -> f32 {
        ((self.step() >> 33) as f32) / (1u64 << 31) as f32
    }

    /// Uniform in [0, 1) from the top 53 bits.
    pub(super) fn f64(&mut self) -> f64 {
        ((self.step() >> 11) as f64) / (1u64 << 53) as f64
    }
}
