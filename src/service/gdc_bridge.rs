//! The one place the service touches GDC (`plpp::gdc`): its settings type,
//! the correction and its result.

pub use crate::gdc::{correct, Corrected, GdcOptions};
