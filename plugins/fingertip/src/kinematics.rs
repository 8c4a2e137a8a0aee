//! Kinematics of the 3-cable fingertip display (Prattichizzo, Chinello, Pacchierotti, Malvezzi,
//! IEEE ToH 2013; docs/fingertip-protocol.md).
//!
//! A static body on the nail carries three motors; each pulls a cable attached to a mobile platform
//! under the finger pad. Anchors `A_i` lie on a circle of radius `r_a` in the body frame (z = 0),
//! platform points `B_i` on a circle of radius `r_b`, both at 90, 210 and 330 degrees. The platform's
//! reduced pose is the approach `d` (toward the body, pressing the finger pad) and the tilts `phi`
//! (about x) and `theta` (about y): its centre is at `(0, 0, -(gap - d))` and its points at
//! `p + R B_i` with `R = Rx(phi) Ry(theta)`. Cable lengths `l_i = |A_i - (p + R B_i)|`; a motor angle
//! is `(l_i0 - l_i) / r_pulley`. All lengths in metres at the API.

use haptix::units::{Rotation, Vec3};
use haptix::{Error, Result};

/// The geometry of one display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Radius of the anchor circle on the body (m). 12 mm.
    pub r_a: f64,
    /// Radius of the attachment circle on the platform (m). 10 mm.
    pub r_b: f64,
    /// Gap between body and platform at rest (m). 15 mm.
    pub gap: f64,
    /// Pulley radius (m). 2 mm.
    pub r_pulley: f64,
    /// Largest approach (m): the platform's stroke. 5 mm.
    pub max_approach: f64,
    /// Largest tilt (rad). 30 degrees.
    pub max_tilt: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            r_a: 0.012,
            r_b: 0.010,
            gap: 0.015,
            r_pulley: 0.002,
            max_approach: 0.005,
            max_tilt: 30f64.to_radians(),
        }
    }
}

/// The platform's reduced pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Approach toward the finger pad (m).
    pub d: f64,
    /// Tilt about x (rad).
    pub phi: f64,
    /// Tilt about y (rad).
    pub theta: f64,
}

const ANGLES_DEG: [f64; 3] = [90.0, 210.0, 330.0];

impl Geometry {
    fn anchor(&self, i: usize) -> Vec3 {
        let a = ANGLES_DEG[i].to_radians();
        Vec3::new(self.r_a * a.cos(), self.r_a * a.sin(), 0.0)
    }

    fn platform_point(&self, i: usize) -> Vec3 {
        let a = ANGLES_DEG[i].to_radians();
        Vec3::new(self.r_b * a.cos(), self.r_b * a.sin(), 0.0)
    }

    fn rotation(pose: &Pose) -> Rotation {
        Rotation::from_rotation_x(pose.phi) * Rotation::from_rotation_y(pose.theta)
    }

    /// Cable lengths of a pose (m): the inverse kinematics.
    pub fn cable_lengths(&self, pose: &Pose) -> [f64; 3] {
        let p = Vec3::new(0.0, 0.0, -(self.gap - pose.d));
        let r = Self::rotation(pose);
        [0, 1, 2].map(|i| (self.anchor(i) - (p + r * self.platform_point(i))).length())
    }

    /// Cable lengths at rest (m).
    pub fn rest_lengths(&self) -> [f64; 3] {
        self.cable_lengths(&Pose::default())
    }

    /// Cable lengths of motor angles (rad from rest).
    pub fn lengths_of_motors(&self, angles: [f64; 3]) -> [f64; 3] {
        let rest = self.rest_lengths();
        [0, 1, 2].map(|i| rest[i] - angles[i] * self.r_pulley)
    }

    /// Motor angles of a pose (rad), zero at rest.
    pub fn motor_angles(&self, pose: &Pose) -> [f64; 3] {
        let (rest, l) = (self.rest_lengths(), self.cable_lengths(pose));
        [0, 1, 2].map(|i| (rest[i] - l[i]) / self.r_pulley)
    }

    /// The pose of given cable lengths: the forward kinematics, by Newton's method on the three
    /// length equations (converges in a few iterations from rest within the workspace).
    pub fn pose_of_lengths(&self, lengths: [f64; 3]) -> Result<Pose> {
        self.pose_of_lengths_from(lengths, Pose::default())
    }

    /// The forward kinematics started from a nearby pose (one or two iterations when tracking).
    pub fn pose_of_lengths_from(&self, lengths: [f64; 3], start: Pose) -> Result<Pose> {
        if lengths.iter().any(|l| !l.is_finite() || *l <= 0.0) {
            return Err(Error::invalid("cable lengths must be finite and > 0"));
        }
        let mut q = [start.d, start.phi, start.theta];
        let f = |q: [f64; 3]| {
            let l = self.cable_lengths(&Pose {
                d: q[0],
                phi: q[1],
                theta: q[2],
            });
            [l[0] - lengths[0], l[1] - lengths[1], l[2] - lengths[2]]
        };
        for _ in 0..50 {
            let r = f(q);
            if r.iter().all(|e| e.abs() < 1e-13) {
                return Ok(Pose {
                    d: q[0],
                    phi: q[1],
                    theta: q[2],
                });
            }
            // Jacobian by central differences (the pose has three numbers; this runs at [main]).
            let h = 1e-7;
            let mut jac = [[0.0; 3]; 3];
            for j in 0..3 {
                let (mut a, mut b) = (q, q);
                a[j] += h;
                b[j] -= h;
                let (fa, fb) = (f(a), f(b));
                for i in 0..3 {
                    jac[i][j] = (fa[i] - fb[i]) / (2.0 * h);
                }
            }
            let m = glam::DMat3::from_cols_array(&[
                jac[0][0], jac[1][0], jac[2][0], jac[0][1], jac[1][1], jac[2][1], jac[0][2],
                jac[1][2], jac[2][2],
            ]);
            if m.determinant().abs() < 1e-18 {
                return Err(Error::invalid(
                    "cable lengths outside the display's workspace",
                ));
            }
            let step = m.inverse() * glam::DVec3::from_array(r);
            q = [q[0] - step.x, q[1] - step.y, q[2] - step.z];
        }
        Err(Error::invalid(
            "forward kinematics did not converge: cable lengths outside the workspace",
        ))
    }

    /// The pose that renders a desired fingertip force `f` (N, fingertip frame, +z presses the finger
    /// pad) on a finger of stiffness `k_f` (N/m): the platform normal along `f`, tilt limited, and an
    /// approach `|f| / k_f` within the stroke. The display only pushes: a non-positive normal gives rest.
    pub fn pose_for_force(&self, f: Vec3, k_f: f64) -> Pose {
        if !(f.is_finite() && k_f > 0.0) || f.z <= 0.0 {
            return Pose::default();
        }
        let n = f.normalize();
        // R = Rx(phi) Ry(theta) maps z to (sin th, -sin phi cos th, cos phi cos th).
        let theta =
            n.x.clamp(-1.0, 1.0)
                .asin()
                .clamp(-self.max_tilt, self.max_tilt);
        let phi = (-n.y).atan2(n.z).clamp(-self.max_tilt, self.max_tilt);
        let d = (f.length() / k_f).clamp(0.0, self.max_approach);
        Pose { d, phi, theta }
    }

    /// The platform normal of a pose (unit, fingertip frame).
    pub fn normal(pose: &Pose) -> Vec3 {
        Self::rotation(pose) * Vec3::Z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_known_cable_lengths() {
        let g = Geometry::default();
        // sqrt(2^2 + 15^2) = 15.133 mm at rest; sqrt(2^2 + 13^2) = 13.153 mm at d = 2 mm.
        for l in g.rest_lengths() {
            assert!((l * 1e3 - 15.133).abs() < 5e-4, "{}", l * 1e3);
        }
        for l in g.cable_lengths(&Pose {
            d: 0.002,
            ..Default::default()
        }) {
            assert!((l * 1e3 - 13.153).abs() < 5e-4, "{}", l * 1e3);
        }
        let m = g.motor_angles(&Pose {
            d: 0.002,
            ..Default::default()
        });
        assert!((m[0] - (15.1327 - 13.1529) * 1e-3 / 0.002).abs() < 1e-3);
    }

    #[test]
    fn forward_of_inverse_is_the_pose() {
        let g = Geometry::default();
        for pose in [
            Pose {
                d: 0.0,
                phi: 0.0,
                theta: 0.0,
            },
            Pose {
                d: 0.002,
                phi: 0.1,
                theta: -0.2,
            },
            Pose {
                d: 0.004,
                phi: -0.3,
                theta: 0.25,
            },
            Pose {
                d: 0.001,
                phi: 0.45,
                theta: 0.0,
            },
        ] {
            let back = g.pose_of_lengths(g.cable_lengths(&pose)).unwrap();
            assert!(
                (back.d - pose.d).abs() < 1e-9
                    && (back.phi - pose.phi).abs() < 1e-9
                    && (back.theta - pose.theta).abs() < 1e-9,
                "{pose:?} -> {back:?}"
            );
        }
        assert!(g.pose_of_lengths([0.0, 0.01, 0.01]).is_err());
        assert!(g.pose_of_lengths([f64::NAN, 0.01, 0.01]).is_err());
    }

    #[test]
    fn force_to_pose() {
        let g = Geometry::default();
        // 1 N straight in on a 0.5 N/mm finger: 2 mm, no tilt.
        let p = g.pose_for_force(Vec3::new(0.0, 0.0, 1.0), 500.0);
        assert!((p.d - 0.002).abs() < 1e-15 && p.phi == 0.0 && p.theta == 0.0);
        // A tilted force: the normal follows it (within the tilt limit).
        let f = Vec3::new(0.2, -0.1, 1.0);
        let p = g.pose_for_force(f, 500.0);
        assert!(
            (Geometry::normal(&p) - f.normalize()).length() < 1e-12,
            "{p:?}"
        );
        // Beyond the limits: tilt and stroke saturate; pulls render nothing.
        let p = g.pose_for_force(Vec3::new(5.0, 0.0, 1.0), 500.0);
        assert!((p.theta - g.max_tilt).abs() < 1e-12);
        assert_eq!(
            g.pose_for_force(Vec3::new(0.0, 0.0, 100.0), 500.0).d,
            g.max_approach
        );
        assert_eq!(
            g.pose_for_force(Vec3::new(0.0, 0.0, -1.0), 500.0),
            Pose::default()
        );
    }
}
