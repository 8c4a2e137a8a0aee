//! Code shared by the example programs: the needle-insertion experiment and its statistics.

pub mod needle;
pub mod plot;
pub mod stats;
