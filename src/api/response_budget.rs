//! The budget of response bytes held in memory across all connections of
//! both listeners. A response that its client does not read stays in
//! memory until it is sent or dropped (the write timeout bounds how long);
//! without a bound, a few hundred slow readers pin gigabytes.
//!
//! Admission: a new request is refused (503 / RESOURCE_EXHAUSTED) before
//! any work is done while the bytes held reach the budget. An admitted
//! request's response is charged when it has been encoded (its size is
//! known only then), and the charge is released when the response body
//! has been handed to the connection in full, or dropped (client gone,
//! write timeout). Requests admitted together may overshoot the budget by
//! what they produce; the admission limits (`--queue-capacity`,
//! `--gdc-queue-capacity`) bound how many run at once.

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

    /// Refuses a new request while the budget is spent.
    pub fn admit(&self) -> Result<()> {
        let held = self.held();
        if held >= self.limit {
            self.metrics.dropped("response_budget");
            return Err(Error::Unavailable(format!(
                "{:.0} MiB of responses wait for their clients to read them, the server's budget (--response-budget-mb {})",
                held as f64 / f64::from(1 << 20),
                self.limit >> 20
            )));
        }
        Ok(())
    }

    /// Charges a response of `bytes`, released when the returned charge
    /// (and every clone of it) is dropped.
    pub fn charge(self: &Arc<Self>, bytes: usize) -> Charge {
        let now = self.held.fetch_add(bytes, Ordering::AcqRel) + bytes;
        self.metrics.response_bytes_held(now);
        Charge(Arc::new(Held {
            budget: self.clone(),
            bytes,
        }))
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
        let c = b.charge(60);
        b.admit().unwrap();
        let c2 = c.clone();
        let d = b.charge(60);
        assert_eq!(b.held(), 120);
        let e = b.admit().unwrap_err();
        assert!(e.to_string().contains("--response-budget-mb"), "{e}");
        drop(d);
        b.admit().unwrap();
        drop(c);
        assert_eq!(b.held(), 60, "a clone still holds the share");
        drop(c2);
        assert_eq!(b.held(), 0);
    }
}
