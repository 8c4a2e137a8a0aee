//! Code shared by the example programs: the needle-insertion experiment and its statistics.

pub use haptix_sim::needle_trial as needle;
pub mod plot;
#[cfg(feature = "render")]
pub mod render;
pub mod stats;
