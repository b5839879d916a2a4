//! The target continuous curve of eq. (1), made of pieces of constant curvature so that every
//! integral the joint-angle fit needs is exact and cheap.
//!
//! Eq. (1), as restated in `paper/NOTES.md`:
//!
//! ```text
//!   dc/ds   = e_r
//!   de_r/ds = κ_y e_p − κ_p e_y
//!   de_p/ds = −κ_y e_r
//!   de_y/ds = κ_p e_r
//! ```
//!
//! i.e. the frame (e_r, e_p, e_y) turns with the body-fixed angular rate ω = κ_p e_p + κ_y e_y
//! per metre of arc. On a piece where (κ_p, κ_y) is constant, ω is a constant body-fixed axis, so
//! the frame is `R(s) = R(s₀) · exp([ω]ₓ (s − s₀))` and the position has a closed form (Rodrigues).
//! Outside [0, length] the curve continues straight (κ = 0), so a body that sticks out of the
//! route's ends still has a well-defined target.

use crate::error::Error;
use crate::MAX_SEGMENTS;
pub use nalgebra::{Matrix3, Rotation3, Vector3};

/// A rotation (nalgebra's), re-exported for users of [`Pose`].
pub type Rotation = Rotation3<f64>;
use serde::{Deserialize, Serialize};

/// A piece of the curve with constant curvature.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Segment {
    /// Arc length of the piece, m (> 0).
    pub length_m: f64,
    /// κ_p: rate of turn about e_p, rad/m.
    pub kappa_p_per_m: f64,
    /// κ_y: rate of turn about e_y, rad/m.
    pub kappa_y_per_m: f64,
}

impl Segment {
    /// A straight piece.
    pub fn straight(length_m: f64) -> Self {
        Segment {
            length_m,
            kappa_p_per_m: 0.0,
            kappa_y_per_m: 0.0,
        }
    }

    /// True where the piece bends.
    pub fn is_curved(&self) -> bool {
        self.kappa_p_per_m != 0.0 || self.kappa_y_per_m != 0.0
    }
}

/// A rigid placement: `rotation` has the world coordinates of e_r, e_p, e_y as its columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position c(s) in the world, m.
    pub position_m: Vector3<f64>,
    /// Frame (e_r, e_p, e_y) in the world.
    pub rotation: Rotation3<f64>,
}

impl Pose {
    /// The world origin with e_r = x, e_p = y, e_y = z.
    pub fn identity() -> Self {
        Pose {
            position_m: Vector3::zeros(),
            rotation: Rotation3::identity(),
        }
    }

    /// Composes `self` with a pose expressed in `self`'s frame.
    pub fn compose(&self, local: &Pose) -> Pose {
        Pose {
            position_m: self.position_m + self.rotation * local.position_m,
            rotation: self.rotation * local.rotation,
        }
    }
}

/// The pose reached after arc `u` from the origin on a piece with body rate `(0, κ_p, κ_y)`.
pub fn local_pose(kappa_p_per_m: f64, kappa_y_per_m: f64, u_m: f64) -> Pose {
    let w = Vector3::new(0.0, kappa_p_per_m, kappa_y_per_m);
    let k = w.norm();
    let ex = Vector3::x();
    if k == 0.0 {
        return Pose {
            position_m: ex * u_m,
            rotation: Rotation3::identity(),
        };
    }
    let a = w / k;
    let theta = k * u_m;
    let (sin, cos) = theta.sin_cos();
    let a_x = a.cross(&ex);
    let a_a_x = a.cross(&a_x);
    let position_m = ex * u_m + a_x * ((1.0 - cos) / k) + a_a_x * (u_m - sin / k);
    // Rodrigues: R = I + sin θ [a]× + (1 − cos θ) [a]×², with the sine and cosine above.
    let k_x = a.cross_matrix();
    let rotation =
        Rotation3::from_matrix_unchecked(Matrix3::identity() + k_x * sin + k_x * k_x * (1.0 - cos));
    Pose {
        position_m,
        rotation,
    }
}

/// A point of a curve with the two directions of its frame the on-curve fit uses
/// ([`Curve::point_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// c(s), m.
    pub position_m: Vector3<f64>,
    /// e_r(s), the tangent.
    pub e_r: Vector3<f64>,
    /// e_y(s).
    pub e_y: Vector3<f64>,
    /// κ_p of the piece at s (0 outside the curve), rad/m.
    pub kappa_p_per_m: f64,
    /// κ_y of the piece at s (0 outside the curve), rad/m.
    pub kappa_y_per_m: f64,
}

/// A target curve: an origin pose and up to [`MAX_SEGMENTS`] constant-curvature pieces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curve {
    count: usize,
    segments: [Segment; MAX_SEGMENTS],
    /// `start_s[k]`: arc at which piece k starts; `start_s[count]` is the length.
    start_s: [f64; MAX_SEGMENTS + 1],
    /// Cumulative ∫κ_p ds and ∫κ_y ds from s = 0 to `start_s[k]`.
    int_p: [f64; MAX_SEGMENTS + 1],
    int_y: [f64; MAX_SEGMENTS + 1],
    /// Pose at `start_s[k]`.
    pose: [Pose; MAX_SEGMENTS + 1],
}

impl Curve {
    /// Builds a curve starting at `origin` (s = 0) from `segments`.
    pub fn new(origin: Pose, segments: &[Segment]) -> Result<Curve, Error> {
        if segments.len() > MAX_SEGMENTS {
            return Err(Error::Capacity {
                what: "curve segments",
                needed: segments.len(),
                capacity: MAX_SEGMENTS,
            });
        }
        let mut c = Curve {
            count: segments.len(),
            segments: [Segment::default(); MAX_SEGMENTS],
            start_s: [0.0; MAX_SEGMENTS + 1],
            int_p: [0.0; MAX_SEGMENTS + 1],
            int_y: [0.0; MAX_SEGMENTS + 1],
            pose: [origin; MAX_SEGMENTS + 1],
        };
        for (k, seg) in segments.iter().enumerate() {
            let field = |name: &str| format!("curve.segments[{k}].{name}");
            if !(seg.length_m.is_finite() && seg.length_m > 0.0) {
                return Err(Error::param(
                    field("length_m"),
                    seg.length_m,
                    "a finite length > 0",
                ));
            }
            for (name, v) in [
                ("kappa_p_per_m", seg.kappa_p_per_m),
                ("kappa_y_per_m", seg.kappa_y_per_m),
            ] {
                if !v.is_finite() {
                    return Err(Error::param(field(name), v, "a finite curvature"));
                }
            }
            c.segments[k] = *seg;
            c.start_s[k + 1] = c.start_s[k] + seg.length_m;
            c.int_p[k + 1] = c.int_p[k] + seg.kappa_p_per_m * seg.length_m;
            c.int_y[k + 1] = c.int_y[k] + seg.kappa_y_per_m * seg.length_m;
            c.pose[k + 1] = c.pose[k].compose(&local_pose(
                seg.kappa_p_per_m,
                seg.kappa_y_per_m,
                seg.length_m,
            ));
        }
        Ok(c)
    }

    /// Total arc length, m.
    pub fn length_m(&self) -> f64 {
        self.start_s[self.count]
    }

    /// The pieces.
    pub fn segments(&self) -> &[Segment] {
        &self.segments[..self.count]
    }

    /// True when every piece bends only about e_p (κ_y = 0): the whole curve then lies in one
    /// plane, the one e_r and e_y span, and e_p is the same everywhere.
    pub fn is_pitch_planar(&self) -> bool {
        self.segments().iter().all(|seg| seg.kappa_y_per_m == 0.0)
    }

    /// Arc at which piece `k` starts (k = count gives the length).
    pub fn segment_start_m(&self, k: usize) -> f64 {
        self.start_s[k]
    }

    /// The pose at s = 0.
    pub fn origin(&self) -> Pose {
        self.pose[0]
    }

    /// Index of the piece containing `s` (pieces are half-open [start, end)), or `None` outside
    /// [0, length).
    pub(crate) fn locate(&self, s: f64) -> Option<usize> {
        if !(s >= 0.0 && s < self.length_m()) {
            return None;
        }
        Some(self.start_s[1..=self.count].partition_point(|&end| end <= s))
    }

    /// (κ_p, κ_y) at `s`, rad/m; zero outside the curve.
    pub fn curvature_at(&self, s: f64) -> (f64, f64) {
        match self.locate(s) {
            Some(k) => (
                self.segments[k].kappa_p_per_m,
                self.segments[k].kappa_y_per_m,
            ),
            None => (0.0, 0.0),
        }
    }

    /// (∫₀ˢ κ_p, ∫₀ˢ κ_y), rad.
    fn cumulative(&self, s: f64) -> (f64, f64) {
        if s <= 0.0 {
            return (0.0, 0.0);
        }
        match self.locate(s) {
            Some(k) => {
                let u = s - self.start_s[k];
                let seg = &self.segments[k];
                (
                    self.int_p[k] + seg.kappa_p_per_m * u,
                    self.int_y[k] + seg.kappa_y_per_m * u,
                )
            }
            None => (self.int_p[self.count], self.int_y[self.count]),
        }
    }

    /// Exact (∫ₐᵇ κ_p ds, ∫ₐᵇ κ_y ds), rad, for any a, b (the integrals of eqs. 3a–3d).
    pub fn integral(&self, a: f64, b: f64) -> (f64, f64) {
        let (pa, ya) = self.cumulative(a);
        let (pb, yb) = self.cumulative(b);
        (pb - pa, yb - ya)
    }

    /// The pose at `s` and κ_p there, with one look-up of the piece (the on-curve fit's inner
    /// loop needs both).
    pub fn pose_and_kappa_p_at(&self, s: f64) -> (Pose, f64) {
        if s < 0.0 {
            return (self.pose[0].compose(&local_pose(0.0, 0.0, s)), 0.0);
        }
        match self.locate(s) {
            Some(k) => {
                let seg = &self.segments[k];
                let u = s - self.start_s[k];
                let start = &self.pose[k];
                let pose = if seg.is_curved() {
                    start.compose(&local_pose(seg.kappa_p_per_m, seg.kappa_y_per_m, u))
                } else {
                    // A straight piece: along e_r, the frame unchanged.
                    Pose {
                        position_m: start.position_m + start.rotation * Vector3::x() * u,
                        rotation: start.rotation,
                    }
                };
                (pose, seg.kappa_p_per_m)
            }
            None => {
                let end = self.pose[self.count];
                (end.compose(&local_pose(0.0, 0.0, s - self.length_m())), 0.0)
            }
        }
    }

    /// Position c(s), e_r(s), e_y(s) and κ_p at `s`: [`Curve::pose_and_kappa_p_at`] without
    /// the whole frame (the on-curve fit's solver needs only these; Rodrigues' formula applied
    /// to the two unit vectors costs a third of building and composing the rotation).
    pub fn point_at(&self, s: f64) -> CurvePoint {
        let (k, u, curved) = if s < 0.0 {
            (0, s, false)
        } else {
            match self.locate(s) {
                Some(k) => (k, s - self.start_s[k], self.segments[k].is_curved()),
                None => (self.count, s - self.length_m(), false),
            }
        };
        let start = &self.pose[k];
        let r = start.rotation.matrix();
        if !curved {
            let e_r = r.column(0).into_owned();
            return CurvePoint {
                position_m: start.position_m + e_r * u,
                e_r,
                e_y: r.column(2).into_owned(),
                kappa_p_per_m: 0.0,
                kappa_y_per_m: 0.0,
            };
        }
        let seg = &self.segments[k];
        // local_pose's construction: axis a = (0, κ_p, κ_y)/κ, angle θ = κu; in the piece's
        // start frame e_x turns to e_x + sin θ a×e_x + (1 − cos θ) a×(a×e_x), and e_z likewise.
        let w = Vector3::new(0.0, seg.kappa_p_per_m, seg.kappa_y_per_m);
        let kappa = w.norm();
        let a = w / kappa;
        let (sin, cos) = (kappa * u).sin_cos();
        let (ex, ez) = (Vector3::x(), Vector3::z());
        let (a_x, a_z) = (a.cross(&ex), a.cross(&ez));
        let (a_a_x, a_a_z) = (a.cross(&a_x), a.cross(&a_z));
        let local_p = ex * u + a_x * ((1.0 - cos) / kappa) + a_a_x * (u - sin / kappa);
        let local_r = ex + a_x * sin + a_a_x * (1.0 - cos);
        let local_y = ez + a_z * sin + a_a_z * (1.0 - cos);
        CurvePoint {
            position_m: start.position_m + r * local_p,
            e_r: r * local_r,
            e_y: r * local_y,
            kappa_p_per_m: seg.kappa_p_per_m,
            kappa_y_per_m: seg.kappa_y_per_m,
        }
    }

    /// Position c(s) and frame (e_r, e_p, e_y) at `s`, exact.
    pub fn pose_at(&self, s: f64) -> Pose {
        if s < 0.0 {
            return self.pose[0].compose(&local_pose(0.0, 0.0, s));
        }
        match self.locate(s) {
            Some(k) => {
                let seg = &self.segments[k];
                self.pose[k].compose(&local_pose(
                    seg.kappa_p_per_m,
                    seg.kappa_y_per_m,
                    s - self.start_s[k],
                ))
            }
            None => {
                let end = self.pose[self.count];
                end.compose(&local_pose(0.0, 0.0, s - self.length_m()))
            }
        }
    }
}

impl Curve {
    /// The arc of the point of the curve nearest to `p`, found by Newton iteration from
    /// `guess_s_m` (the curve's pieces are smooth; a guess within a few centimetres converges).
    pub fn nearest_arc(&self, p: &Vector3<f64>, guess_s_m: f64) -> f64 {
        // Newton on f(s) = (p − c(s))·e_r(s), f'(s) = −1 + (p − c)·(κ_y e_p − κ_p e_y) by eq. (1).
        let mut s = guess_s_m;
        for _ in 0..16 {
            let pose = self.pose_at(s);
            let (kp, ky) = self.curvature_at(s);
            let d = p - pose.position_m;
            let f = d.dot(&(pose.rotation * Vector3::x()));
            let df = -1.0 + d.dot(&(pose.rotation * Vector3::new(0.0, ky, -kp)));
            let step = if df < -0.1 { -f / df } else { f };
            s += step;
            if step.abs() < 1e-13 {
                break;
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::FRAC_PI_2;

    fn quarter_up(radius: f64) -> Curve {
        // Straight 1 m, then a 90° bend toward +e_y (κ_p < 0), then straight 1 m.
        let k = 1.0 / radius;
        Curve::new(
            Pose::identity(),
            &[
                Segment::straight(1.0),
                Segment {
                    length_m: FRAC_PI_2 * radius,
                    kappa_p_per_m: -k,
                    kappa_y_per_m: 0.0,
                },
                Segment::straight(1.0),
            ],
        )
        .unwrap()
    }

    #[test]
    fn point_at_is_the_pose_s_position_tangent_and_up() {
        // Pieces bending about e_p, e_y and both, and the straight extensions at either end.
        let c = Curve::new(
            Pose::identity(),
            &[
                Segment::straight(0.5),
                Segment {
                    length_m: 0.3,
                    kappa_p_per_m: -4.0,
                    kappa_y_per_m: 0.0,
                },
                Segment {
                    length_m: 0.4,
                    kappa_p_per_m: 0.0,
                    kappa_y_per_m: 3.0,
                },
                Segment {
                    length_m: 0.2,
                    kappa_p_per_m: 2.5,
                    kappa_y_per_m: -1.5,
                },
                Segment::straight(0.3),
            ],
        )
        .unwrap();
        for i in 0..=400 {
            let s = -0.3 + 2.3 * i as f64 / 400.0;
            let (pose, kappa_p) = c.pose_and_kappa_p_at(s);
            let pt = c.point_at(s);
            assert_relative_eq!(pt.position_m, pose.position_m, epsilon = 1e-14);
            assert_relative_eq!(pt.e_r, pose.rotation * Vector3::x(), epsilon = 1e-14);
            assert_relative_eq!(pt.e_y, pose.rotation * Vector3::z(), epsilon = 1e-14);
            assert_eq!(pt.kappa_p_per_m, kappa_p, "at s = {s}");
        }
    }

    #[test]
    fn quarter_bend_ends_where_geometry_says() {
        let r = 0.2;
        let c = quarter_up(r);
        let end = c.pose_at(c.length_m());
        assert_relative_eq!(
            end.position_m,
            Vector3::new(1.0 + r, 0.0, r + 1.0),
            epsilon = 1e-12
        );
        // e_r now points up.
        assert_relative_eq!(end.rotation * Vector3::x(), Vector3::z(), epsilon = 1e-12);
        assert_relative_eq!(c.integral(-5.0, 10.0).0, -FRAC_PI_2, epsilon = 1e-12);
    }

    #[test]
    fn frame_satisfies_eq1_numerically() {
        // Mixed κ_p and κ_y: check de_r/ds = κ_y e_p − κ_p e_y and dc/ds = e_r by differences.
        let c = Curve::new(
            Pose::identity(),
            &[Segment {
                length_m: 2.0,
                kappa_p_per_m: 1.3,
                kappa_y_per_m: -0.7,
            }],
        )
        .unwrap();
        let h = 1e-6;
        for s in [0.1, 0.77, 1.5] {
            let p0 = c.pose_at(s - h);
            let p1 = c.pose_at(s + h);
            let p = c.pose_at(s);
            let (er, ep, ey) = (
                p.rotation * Vector3::x(),
                p.rotation * Vector3::y(),
                p.rotation * Vector3::z(),
            );
            let der = (p1.rotation * Vector3::x() - p0.rotation * Vector3::x()) / (2.0 * h);
            let dep = (p1.rotation * Vector3::y() - p0.rotation * Vector3::y()) / (2.0 * h);
            let dey = (p1.rotation * Vector3::z() - p0.rotation * Vector3::z()) / (2.0 * h);
            let dc = (p1.position_m - p0.position_m) / (2.0 * h);
            assert_relative_eq!(dc, er, epsilon = 1e-7);
            assert_relative_eq!(der, ep * -0.7 - ey * 1.3, epsilon = 1e-6);
            assert_relative_eq!(dep, er * 0.7, epsilon = 1e-6);
            assert_relative_eq!(dey, er * 1.3, epsilon = 1e-6);
        }
    }

    #[test]
    fn integral_is_exact_across_pieces_and_outside() {
        let c = quarter_up(0.25);
        let k = -4.0;
        // From inside the first straight to the middle of the bend.
        let mid = 1.0 + FRAC_PI_2 * 0.25 / 2.0;
        assert_relative_eq!(c.integral(0.5, mid).0, k * (mid - 1.0), epsilon = 1e-14);
        assert_eq!(c.integral(-3.0, -1.0), (0.0, 0.0));
        assert_relative_eq!(c.integral(mid, 100.0).0, -FRAC_PI_2 / 2.0, epsilon = 1e-14);
        // Antisymmetric in its limits.
        assert_eq!(c.integral(mid, 0.5).0, -c.integral(0.5, mid).0);
    }

    #[test]
    fn straight_extensions_beyond_the_ends() {
        let c = quarter_up(0.25);
        assert_relative_eq!(
            c.pose_at(-0.5).position_m,
            Vector3::new(-0.5, 0.0, 0.0),
            epsilon = 1e-12
        );
        let end = c.pose_at(c.length_m());
        let beyond = c.pose_at(c.length_m() + 0.3);
        assert_relative_eq!(
            beyond.position_m - end.position_m,
            Vector3::z() * 0.3,
            epsilon = 1e-12
        );
    }

    #[test]
    fn nearest_arc_finds_the_foot_point() {
        let c = quarter_up(0.25);
        let s = 1.2;
        let pose = c.pose_at(s);
        let p = pose.position_m + pose.rotation * Vector3::new(0.0, 0.03, 0.04);
        assert_relative_eq!(c.nearest_arc(&p, s + 0.05), s, epsilon = 1e-9);
    }

    #[test]
    fn rejects_bad_segments() {
        let e = Curve::new(
            Pose::identity(),
            &[Segment::straight(1.0), Segment::straight(0.0)],
        )
        .unwrap_err();
        assert!(e.to_string().contains("curve.segments[1].length_m"), "{e}");
        let many = vec![Segment::straight(1.0); MAX_SEGMENTS + 1];
        assert!(matches!(
            Curve::new(Pose::identity(), &many),
            Err(Error::Capacity { .. })
        ));
    }
}
