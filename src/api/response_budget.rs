//! The budget of response bytes held in memory across all connections of
//! both listeners. A response that its client does not read stays in
//! memory until it is sent or dropped (the write timeout bounds how long);
//! without a bound, a few hundred slow readers pin gigabytes.
//!
//! Admission: a new request is refused (503 / RESOURCE_EXHAUSTED) before
//! any work is done while the bytes held reach the budget. An admitted
//! request's response is charged when it has been encoded (its size is
//! known only then): if it does not fit beside what is held, it is
//! refused the same way, before its body is built, so that requests
//! admitted together cannot overshoot the budget (one response larger
//! than the whole budget is let through when nothing else is held). The
//! charge is released when the response body has been handed to the
//! connection in full, or dropped (client gone, write timeout).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::service::metrics::Metrics;

/// Response bytes held, against a limit.
pub struct ResponseBudget {
    limit: usize,
    held: AtomicUsize,
    metrics: Arc<Metrics>,
}

impl ResponseBudget {
    pub fn new(limit: usize, metrics: Arc<Metrics>) -> Arc<Self> {
        metrics.response_bytes_held(0);
        Arc::new(ResponseBudget {
            limit,
            held: AtomicUsize::new(0),
            metrics,
        })
    }

    /// Bytes held now.
    pub fn held(&self) -> usize {
        self.held.load(Ordering::Acquire)
    }

    fn refusal(&self, held: usize) -> Error {
        self.metrics.dropped("response_budget");
        Error::Unavailable(format!(
            "{:.0} MiB of responses wait for their clients to read them, the server's budget (--response-budget-mb {})",
            held as f64 / f64::from(1 << 20),
            self.limit >> 20
        ))
    }

    /// Refuses a new request while the budget is spent.
    pub fn admit(&self) -> Result<()> {
        let held = self.held();
        if held >= self.limit {
            return Err(self.refusal(held));
        }
        Ok(())
    }

    /// Charges a response of `bytes`, released when the returned charge
    /// (and every clone of it) is dropped; refuses it when it does not fit
    /// beside what is held.
    pub fn charge(self: &Arc<Self>, bytes: usize) -> Result<Charge> {
        let mut held = self.held();
        loop {
            if held > 0 && held.saturating_add(bytes) > self.limit {
                return Err(self.refusal(held));
            }
            match self.held.compare_exchange_weak(
                held,
                held + bytes,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => break,
                Err(now) => held = now,
            }
        }
        self.metrics.response_bytes_held(held + bytes);
        Ok(Charge(Arc::new(Held {
            budget: self.clone(),
            bytes,
        })))
    }
}

struct Held {
    budget: Arc<ResponseBudget>,
    bytes: usize,
}

impl Drop for Held {
    fn drop(&mut self) {
        let b = &self.budget;
        let now = b.held.fetch_sub(self.bytes, Ordering::AcqRel) - self.bytes;
        b.metrics.response_bytes_held(now);
    }
}

/// A response's share of the budget. Cloneable so that it can ride in a
/// response's extensions (which need `Clone`); the share is released when
/// the last clone is dropped. The listener moves it from the extensions
/// into the response body, which drops it when the body is done.
#[derive(Clone)]
pub struct Charge(Arc<Held>);

impl std::fmt::Debug for Charge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Charge").field(&self.0.bytes).finish()
    }
}

impl Charge {
    pub fn bytes(&self) -> usize {
        self.0.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_while_spent_and_frees_on_drop() {
        let b = ResponseBudget::new(100, Arc::new(Metrics::new()));
        b.admit().unwrap();
        let c = b.charge(60).unwrap();
        b.admit().unwrap();
        // 60 + 60 does not fit: refused before the response is built.
        let e = b.charge(60).unwrap_err();
        assert!(e.to_string().contains("--response-budget-mb"), "{e}");
        let c2 = c.clone();
        let d = b.charge(40).unwrap();
        assert_eq!(b.held(), 100);
        b.admit().unwrap_err();
        drop(d);
        b.admit().unwrap();
        drop(c);
        assert_eq!(b.held(), 60, "a clone still holds the share");
        drop(c2);
        assert_eq!(b.held(), 0);
        // Alone, a response larger than the budget goes through.
        let big = b.charge(500).unwrap();
        assert_eq!(big.bytes(), 500);
    }
}
