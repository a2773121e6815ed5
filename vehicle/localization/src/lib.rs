//! Localization against a point-cloud map, after the paper's vehicle (de
//! Groot et al., Sec. "Localization and Mapping", which follows Autoware):
//! NDT scan matching ([`ndt`]) on a voxelised map ([`map`]), and the EKF
//! that fuses its poses with the twist ([`ekf`]).
//!
//! Pure, deterministic and I/O-free: it takes points and parameters and
//! returns poses. It imports nothing from the simulator; the file formats
//! are in `tandem-pointcloud` and the wiring in the agent. The design note
//! is `README.md` next to this crate.
pub mod downsample;
pub mod ekf;
pub mod line_search;
pub mod localizer;
pub mod map;
pub mod ndt;
pub mod pose;

pub use ekf::{Ekf, EkfError, EkfParams, EkfState, PoseMeasurement, Rejection, TwistMeasurement};
pub use localizer::{Fix, Localizer, LocalizerError, LocalizerParams, LocalizerState, LocalizerStats, ScanOutcome};
pub use map::{MapError, MapParams, NdtMap};
pub use ndt::{MatchStatus, NdtError, NdtMatch, NdtMatcher, NdtParams, ScoreKind};
use serde::Deserialize;

/// `[localization]` of `config/vehicle.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalizationParams {
    /// The map's voxels.
    pub map: MapParams,
    /// The matcher.
    pub ndt: NdtParams,
    /// The pose/twist filter.
    pub ekf: EkfParams,
    /// Start-up, loss and the noise handed to the EKF.
    pub localizer: LocalizerParams,
    /// Voxel leaf of the scan before matching, m.
    pub scan_leaf_m: f64,
}

/// `[localization]` of `config/vehicle.toml`, where the parameters are
/// defined (tests only).
#[cfg(test)]
pub(crate) fn configured() -> LocalizationParams {
    let text = include_str!("../../../config/vehicle.toml");
    let mut doc: toml::Table = toml::from_str(text).expect("config/vehicle.toml parses");
    doc.remove("localization")
        .expect("a [localization] section")
        .try_into()
        .expect("[localization] fits")
}
