//! The one place the service touches GDC. `plpp::gdc` is being written on
//! main; until it is merged here this file holds a stand-in with the same
//! public API (`GdcOptions`, `correct`, `Corrected { depth, diagnostics }`),
//! which refuses to run. After merging main, the whole body becomes:
//!
//! ```ignore
//! pub use crate::gdc::{correct, Corrected, GdcOptions};
//! ```

pub use stand_in::{correct, Corrected, GdcOptions};

mod stand_in {
    use serde::{Deserialize, Serialize};

    use crate::camera::Calibration;
    use crate::depth::DepthMap;
    use crate::error::{Error, Result};

    /// Stand-in for `plpp::gdc::GdcOptions` (accepts any settings object).
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct GdcOptions(serde_json::Map<String, serde_json::Value>);

    impl GdcOptions {
        /// Stand-in for `GdcOptions::validate`.
        pub fn validate(&self) -> Result<()> {
            Ok(())
        }
    }

    /// Stand-in for `plpp::gdc::Corrected`.
    #[derive(Clone, Debug)]
    pub struct Corrected {
        pub depth: DepthMap,
        pub diagnostics: serde_json::Value,
    }

    /// Stand-in for `plpp::gdc::correct`: GDC is not in this build.
    pub fn correct(
        _depth: &DepthMap,
        _calib: &Calibration,
        _lidar: &DepthMap,
        _opts: &GdcOptions,
    ) -> Result<Corrected> {
        Err(Error::Model(
            "GDC is not in this build (plpp::gdc not merged yet)".into(),
        ))
    }
}
