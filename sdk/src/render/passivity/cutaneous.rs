//! Cutaneous compensation: the force the passivity layer cut off, `tau_C = tau_TL,m - tau_PL,m`,
//! rendered on the fingertip instead (docs/passivity.md).
//!
//! The cut is mapped from the master frame to the fingertip frame; the display only pushes, so a
//! negative normal component is clipped at zero, and the clipped part is reported, never silently
//! dropped.

use crate::units::{Rotation, Vec3};

/// The map from the master frame to the fingertip frame (+z presses into the finger pad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutaneousMap {
    /// Rotation from master axes to fingertip axes.
    pub rotation: Rotation,
    /// Gain on the force (dimensionless), 1 by default.
    pub gain: f64,
}

impl Default for CutaneousMap {
    fn default() -> Self {
        CutaneousMap {
            rotation: super::needle_fingertip_rotation(),
            gain: 1.0,
        }
    }
}

impl CutaneousMap {
    /// Maps a master-frame force to the fingertip frame: (what the display renders, what was
    /// clipped because the display cannot pull).
    #[inline]
    pub fn map(&self, tau_c: Vec3) -> (Vec3, Vec3) {
        let f = self.rotation * (tau_c * self.gain);
        if f.z >= 0.0 {
            (f, Vec3::ZERO)
        } else {
            // Without a normal push the platform cannot hold a tangential force either.
            (Vec3::ZERO, f)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pushes_only_and_reports_the_clip() {
        let m = CutaneousMap::default();
        // The needle pushed back out (-z on the master) presses the finger pad (+z).
        let (r, c) = m.map(Vec3::new(0.0, 0.0, -1.5));
        assert!((r - Vec3::new(0.0, 0.0, 1.5)).length() < 1e-12 && c == Vec3::ZERO);
        // A pull cannot be rendered: clipped and reported.
        let (r, c) = m.map(Vec3::new(0.0, 0.0, 0.7));
        assert_eq!(r, Vec3::ZERO);
        assert!((c.z + 0.7).abs() < 1e-12);
    }
}
