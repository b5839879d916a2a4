//! Forward kinematics of the realistic model: joint angles → the pose of every link, joint and
//! wheel. Used by the simulator, the plots and the tests; not on the per-tick path.
//!
//! The chain is walked from the head to the tail with the crate's joint convention: each link is
//! l long and extends backward (−e_r) from the joint ahead of it; at yaw joint i the link behind
//! is turned by φ_i about the local e_y, at pitch joint i by ψ_i about the local e_p. The result
//! is in the *head frame* (head tip at the origin, link 1 along +x); [`Body::placed`] moves it into
//! the world and [`fit_pose`] finds the placement that best matches points on a curve.

use crate::curve::{Curve, Pose};
use crate::robot::RobotParams;
use crate::scheduler::{Mode, Plan};
use crate::MAX_UNITS;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Poses of the body's parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Number of units n.
    pub units: usize,
    /// The head tip, m.
    pub head_m: Vector3<f64>,
    /// Yaw joint i+1, m.
    pub yaw_m: [Vector3<f64>; MAX_UNITS],
    /// Wheel axle i+1 (pitch joint i+1; index n−1 is the tail end), m.
    pub axle_m: [Vector3<f64>; MAX_UNITS],
    /// Frame of link k+1 (k = 0..2n−1); its y column is the axle direction of the wheels on it.
    pub link: [Rotation3<f64>; 2 * MAX_UNITS],
}

impl Body {
    /// Computes the body in the head frame from yaw angles (n) and pitch angles (n − 1).
    pub fn from_angles(yaw_rad: &[f64], pitch_rad: &[f64], link_length_m: f64) -> Body {
        let n = yaw_rad.len();
        let mut body = Body {
            units: n,
            head_m: Vector3::zeros(),
            yaw_m: [Vector3::zeros(); MAX_UNITS],
            axle_m: [Vector3::zeros(); MAX_UNITS],
            link: [Rotation3::identity(); 2 * MAX_UNITS],
        };
        let mut rot = Rotation3::identity();
        let mut p = Vector3::zeros();
        for u in 0..n {
            body.link[2 * u] = rot;
            p -= rot * Vector3::x() * link_length_m;
            body.yaw_m[u] = p;
            rot *= Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad[u]);
            body.link[2 * u + 1] = rot;
            p -= rot * Vector3::x() * link_length_m;
            body.axle_m[u] = p;
            if u + 1 < n {
                rot *= Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_rad[u]);
            }
        }
        body
    }

    /// The same body moved by `pose`.
    pub fn placed(&self, pose: &Pose) -> Body {
        let mut b = *self;
        let t = |v: &Vector3<f64>| pose.position_m + pose.rotation * v;
        b.head_m = t(&self.head_m);
        for u in 0..self.units {
            b.yaw_m[u] = t(&self.yaw_m[u]);
            b.axle_m[u] = t(&self.axle_m[u]);
            b.link[2 * u] = pose.rotation * self.link[2 * u];
            b.link[2 * u + 1] = pose.rotation * self.link[2 * u + 1];
        }
        b
    }

    /// The axle direction (unit) of wheel axle `a` (0-based), on the link that carries it.
    pub fn axle_direction(&self, a: usize) -> Vector3<f64> {
        self.link[2 * a + 1] * Vector3::y()
    }
}

/// The worst distance of a normal-mode module's joints (its yaw joints and middle axle) from
/// the target curve at their arcs in `plan`, m: how well the body follows the curve where the
/// paper's normal mode says it should (0 with no module in normal mode).
pub fn tracking_error_m(body: &Body, plan: &Plan, curve: &Curve, link_length_m: f64) -> f64 {
    let arcs = plan.arcs(link_length_m);
    let mut worst: f64 = 0.0;
    for j in 0..plan.modules {
        if plan.mode[j] != Mode::Normal {
            continue;
        }
        let f = 2 * j;
        for (pos, s) in [
            (body.yaw_m[f + 1], arcs.yaw_s_m[f + 1]),
            (body.axle_m[f + 1], arcs.axle_s_m[f + 1]),
            (body.yaw_m[f + 2], arcs.yaw_s_m[f + 2]),
        ] {
            worst = worst.max((pos - curve.pose_at(s).position_m).norm());
        }
    }
    worst
}

/// The best rigid placement (least squares, Kabsch) mapping `body_points` onto `targets`.
pub fn fit_pose(body_points: &[Vector3<f64>], targets: &[Vector3<f64>]) -> Pose {
    let k = body_points.len().min(targets.len()) as f64;
    let pc: Vector3<f64> = body_points.iter().sum::<Vector3<f64>>() / k;
    let qc: Vector3<f64> = targets.iter().sum::<Vector3<f64>>() / k;
    let mut h = Matrix3::zeros();
    for (p, q) in body_points.iter().zip(targets) {
        h += (p - pc) * (q - qc).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (vt.transpose() * u.transpose()).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let r = vt.transpose() * fix * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    Pose {
        position_m: qc - rotation * pc,
        rotation,
    }
}

/// The points by which the body is placed on `curve` (moved by `offset_m` along −e_y of the
/// curve frame), paired with their targets.
///
/// The body is held by its braced modules, so those are what place it: both end axles of every
/// module in anti-slip mode (they sit on the contact line), plus a point [`ROLL_LEVER`]·l along
/// the pitch axis at each, which pins the roll about the body's line. The head unit is a cantilever and is not
/// used. With no module braced, every module end is used instead. `only` restricts the set to
/// one module (placement as seen from that module's bracing).
pub fn simplified_targets(
    body: &Body,
    plan: &Plan,
    curve: &Curve,
    offset_m: f64,
    robot: &RobotParams,
    only: Option<usize>,
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let axle_s_m = plan.arcs(robot.link_length_m).axle_s_m;
    simplified_targets_at(body, plan, &axle_s_m, curve, offset_m, robot, only)
}

/// [`simplified_targets`] with the braced axles' arcs given (`axle_s_m`, indexed like the
/// plan's arcs) instead of the plan's.
pub fn simplified_targets_at(
    body: &Body,
    plan: &Plan,
    axle_s_m: &[f64; MAX_UNITS],
    curve: &Curve,
    offset_m: f64,
    robot: &RobotParams,
    only: Option<usize>,
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let l = robot.link_length_m;
    let at = |s: f64| {
        let p = curve.pose_at(s);
        (
            p.position_m - p.rotation * Vector3::z() * offset_m,
            p.rotation * Vector3::y(),
        )
    };
    let braced = (0..plan.modules).any(|j| plan.mode[j] == Mode::AntiSlip);
    let mut body_pts = Vec::with_capacity(8 * plan.modules);
    let mut targets = Vec::with_capacity(8 * plan.modules);
    for j in 0..plan.modules {
        let wanted = match only {
            Some(k) => k == j,
            None => !braced || plan.mode[j] == Mode::AntiSlip,
        };
        if !wanted {
            continue;
        }
        for a in [2 * j, 2 * j + 2] {
            let (q, e_p) = at(axle_s_m[a]);
            body_pts.push(body.axle_m[a]);
            targets.push(q);
            body_pts.push(body.axle_m[a] + body.axle_direction(a) * (ROLL_LEVER * l));
            targets.push(q + e_p * (ROLL_LEVER * l));
        }
    }
    (body_pts, targets)
}

/// Places the body computed from `yaw`/`pitch` by the least-squares fit of its braced modules'
/// axles to the contact line (`curve` moved by `offset_m` along −e_y: 0 when `curve` is the
/// contact line; D_eff/2 − r when it is the centre axis), starting from their arcs in the plan.
pub fn place_on_curve(
    yaw_rad: &[f64],
    pitch_rad: &[f64],
    plan: &Plan,
    curve: &Curve,
    offset_m: f64,
    robot: &RobotParams,
) -> Body {
    let axle_s_m = plan.arcs(robot.link_length_m).axle_s_m;
    place_on_curve_at(yaw_rad, pitch_rad, plan, &axle_s_m, curve, offset_m, robot)
}

/// [`place_on_curve`] starting from the braced axles' arcs `axle_s_m` instead of the plan's (the
/// on-curve fit's arcs, [`crate::fit::FittedBody::axle_s_m`], where the braced modules ahead of a
/// bend are).
pub fn place_on_curve_at(
    yaw_rad: &[f64],
    pitch_rad: &[f64],
    plan: &Plan,
    axle_s_m: &[f64; MAX_UNITS],
    curve: &Curve,
    offset_m: f64,
    robot: &RobotParams,
) -> Body {
    let body = Body::from_angles(yaw_rad, pitch_rad, robot.link_length_m);
    let mut axle_s_m = *axle_s_m;
    let mut placed = body;
    // The braced modules sit on the wall; the plan's arcs say where along it, to start with.
    // Each pass moves every braced axle's target to its foot on the contact line (the foot on
    // the curve: the offset is along e_y, normal to e_r) and places the body again, so a body
    // whose braced modules are consistent with the pipe is placed with all of them on it.
    for pass in 0..=PLACEMENT_PASSES {
        if pass > 0 {
            for (a, s) in axle_s_m.iter_mut().enumerate().take(body.units) {
                *s = curve.nearest_arc(&placed.axle_m[a], *s);
            }
        }
        let (pts, targets) =
            simplified_targets_at(&body, plan, &axle_s_m, curve, offset_m, robot, None);
        placed = body.placed(&fit_pose(&pts, &targets));
    }
    placed
}

/// How far along each braced axle its direction's point lies, in links. The points pin the roll
/// about the body's line (the one motion the axles' positions leave free when they are in a
/// line); short, so that a braced wheel turned about the wall's normal (its end yaw joint's
/// share of a heading the chain brings in: the on-curve fit off the pitch plane) does not turn
/// the whole body against its axles' positions. Until 2026-12-24 a whole link (1.0), which with
/// the braced wheels turned 0.27 rad in case 4 swung the tail 4 mm off the wall where the
/// fitted chain had it on the line.
pub const ROLL_LEVER: f64 = 0.05;

/// Refinements of [`place_on_curve`] after the placement at the plan's arcs.
pub const PLACEMENT_PASSES: usize = 3;

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn straight_body_lies_along_minus_x() {
        let b = Body::from_angles(&[0.0; 3], &[0.0; 2], 0.1);
        assert_relative_eq!(b.axle_m[2], Vector3::new(-0.6, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(b.yaw_m[1], Vector3::new(-0.3, 0.0, 0.0), epsilon = 1e-12);
    }

    #[test]
    fn positive_pitch_lifts_the_link_behind_toward_plus_ey() {
        // Convention check: +ψ turns the link behind about +e_p, so walking backward it rises.
        let b = Body::from_angles(&[0.0, 0.0], &[0.3], 0.1);
        assert!(b.axle_m[1].z > 0.0);
        let b = Body::from_angles(&[0.3, 0.0], &[0.0], 0.1);
        assert!(
            b.axle_m[0].y < 0.0,
            "+φ turns the link behind about +e_y: walking backward it goes to −y"
        );
    }

    #[test]
    fn fit_recovers_a_rigid_motion() {
        let pts = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 2.0, 0.5),
            Vector3::new(0.3, 0.1, -1.0),
        ];
        let pose = Pose {
            position_m: Vector3::new(0.5, -1.0, 2.0),
            rotation: Rotation3::from_euler_angles(0.3, -0.4, 1.1),
        };
        let moved: Vec<_> = pts
            .iter()
            .map(|p| pose.position_m + pose.rotation * p)
            .collect();
        let fit = fit_pose(&pts, &moved);
        assert_relative_eq!(fit.position_m, pose.position_m, epsilon = 1e-9);
        assert_relative_eq!(
            fit.rotation.matrix(),
            pose.rotation.matrix(),
            epsilon = 1e-9
        );
    }
}
