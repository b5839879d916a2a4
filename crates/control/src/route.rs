//! Curve design from a pipe route: the fittings a user can name (straight, elbow, tee) turned
//! into the target curve of eq. (1) in the robot's body frame, its pose in the world, the curved
//! regions the mode scheduler must pass, and a model of the pipe's bore for checking that the
//! body stays inside it.
//!
//! The curve runs either along the pipe's centre axis (the paper's case 3) or along the *contact
//! line*, the line of the end wheels' axles when they touch the wall on the body's −e_y side
//! (cases 1, 2, 4), a distance D_eff/2 − r from the axis. Both are carried along the pipe
//! without twist, so a bend of centreline radius R toward the unit direction n (in the pipe's
//! cross-section) is, in the body frame with n = n_p e_p + n_y e_y,
//!
//! ```text
//!   radius on the curve   R' = R            (centre)      R' = R + d·n_y   (wall, d = D_eff/2 − r)
//!   curvature             κ_p = −n_y / R',  κ_y = n_p / R'
//!   with                  n_p = sin(α − φ), n_y = cos(α − φ)      (α: robot roll, φ: bend direction)
//! ```
//!
//! A tee is modelled by the path the robot takes through it: its run as a straight, its branch
//! as a bend of the sweep radius. The opening of the other outlet is not modelled (the bore is
//! taken as the swept tube, which is the conservative choice for "wheels inside the pipe").

use crate::curve::{Curve, Pose, Segment};
use crate::error::{non_negative, positive, Error};
use crate::geometry::AntiSlip;
use crate::robot::RobotParams;
use crate::{MAX_REGIONS, MAX_SEGMENTS};
use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

/// Longest route accepted, m: far beyond any tether (the paper's robot is cabled), short
/// enough that arc positions keep sub-micrometre precision in f64.
pub const MAX_ROUTE_M: f64 = 1000.0;
/// Largest bend radius accepted, m: at 100 m a link's chord (l = 88 mm) departs from the arc by
/// its sagitta l²/8R = 9.7 µm, far inside the 3 mm press margin, so a larger bend is a
/// straight to the robot; the numbers that break runs (1e308) are refused.
pub const MAX_BEND_RADIUS_M: f64 = 100.0;
/// Widest bore accepted, m: the robot cannot brace much past 0.3 m (`pipesnake analyze
/// geometry`); this only keeps the arithmetic meaningful.
pub const MAX_BORE_M: f64 = 2.0;

fn at_most(name: &str, v: f64, max: f64) -> Result<(), Error> {
    if v <= max {
        Ok(())
    } else {
        Err(Error::param(name, v, format!("at most {max}")))
    }
}

/// Which outlet of a tee the robot takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeeOutlet {
    /// Straight through the run.
    Run,
    /// Into the branch, through the sweep.
    Branch,
}

/// One fitting of a pipe route.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fitting {
    /// A straight pipe.
    Straight {
        /// Length along the axis, m.
        length_m: f64,
    },
    /// An elbow.
    Elbow {
        /// Bend angle, rad, in (0, π].
        angle_rad: f64,
        /// Centreline radius, m (larger than the pipe's inner radius).
        radius_m: f64,
        /// Bend direction about the pipe axis (crate conventions), rad.
        direction_rad: f64,
    },
    /// A tee (for VUDT200, a DV "90° Y" whose branch joins through a curved sweep).
    Tee {
        /// The outlet taken.
        outlet: TeeOutlet,
        /// Centreline radius of the branch sweep, m.
        sweep_radius_m: f64,
        /// Angle between run and branch, rad (π/2 for a 90° tee).
        branch_angle_rad: f64,
        /// Direction of the branch about the pipe axis, rad.
        direction_rad: f64,
        /// Length of the run through the tee, m (used when `outlet = run`).
        run_length_m: f64,
    },
}

/// Where the target curve runs in the pipe's cross-section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CurveMode {
    /// Along the contact line on the body's −e_y side (the paper's cases 1, 2, 4).
    #[default]
    Wall,
    /// Along the pipe's centre axis (the paper's case 3).
    Centre,
}

/// A pipe route and how the robot sits in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    /// Inner diameter D of the pipe and its fittings, m (VU 200: 0.203).
    pub inner_diameter_m: f64,
    /// Roll α of the robot about the pipe axis, rad (cases 3, 4: −π/4, −π/2).
    #[serde(default)]
    pub roll_rad: f64,
    /// Where the curve runs.
    #[serde(default)]
    pub curve_mode: CurveMode,
    /// How much further than bare contact the zigzag presses, m.
    #[serde(default = "default_press_margin_m")]
    pub press_margin_m: f64,
    /// Yaw of the first straight about world z, rad (0: along +x).
    #[serde(default)]
    pub heading_rad: f64,
    /// The fittings, entrance first.
    pub fittings: Vec<Fitting>,
}

fn default_press_margin_m() -> f64 {
    0.003
}

/// A curved part of the target curve, [start_s_m, end_s_m), that modules pass in normal mode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Region {
    /// Arc where the curved part starts, m.
    pub start_s_m: f64,
    /// Arc where it ends, m.
    pub end_s_m: f64,
}

/// The curved regions of a route, after merging those too close to pass one by one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Regions {
    count: usize,
    items: [Region; MAX_REGIONS],
}

impl Regions {
    /// Builds from a list of regions in increasing s.
    pub fn new(list: &[Region]) -> Result<Self, Error> {
        if list.len() > MAX_REGIONS {
            return Err(Error::Capacity {
                what: "curved regions",
                needed: list.len(),
                capacity: MAX_REGIONS,
            });
        }
        let mut items = [Region::default(); MAX_REGIONS];
        items[..list.len()].copy_from_slice(list);
        Ok(Regions {
            count: list.len(),
            items,
        })
    }

    /// The regions, in increasing s.
    pub fn as_slice(&self) -> &[Region] {
        &self.items[..self.count]
    }
}

/// One piece of the pipe's centre line, in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CentrePiece {
    /// A straight piece from `start_m` along the unit `direction`.
    Line {
        /// Start point, m.
        start_m: Vector3<f64>,
        /// Unit direction.
        direction: Vector3<f64>,
        /// Length, m.
        length_m: f64,
    },
    /// A circular arc about `centre_m`, turning about the unit `axis`.
    Arc {
        /// Centre of the bend, m.
        centre_m: Vector3<f64>,
        /// Unit axis of the turn (right-handed).
        axis: Vector3<f64>,
        /// Start point of the arc minus the centre, m.
        start_offset_m: Vector3<f64>,
        /// Turned angle, rad.
        angle_rad: f64,
    },
}

impl CentrePiece {
    /// Nearest point of the piece to `p`.
    pub fn nearest(&self, p: &Vector3<f64>) -> Vector3<f64> {
        match *self {
            CentrePiece::Line {
                start_m,
                direction,
                length_m,
            } => {
                let t = (p - start_m).dot(&direction).clamp(0.0, length_m);
                start_m + direction * t
            }
            CentrePiece::Arc {
                centre_m,
                axis,
                start_offset_m,
                angle_rad,
            } => {
                let v = p - centre_m;
                let v_plane = v - axis * v.dot(&axis);
                let radius = start_offset_m.norm();
                let u0 = start_offset_m / radius;
                let u1 = axis.cross(&u0);
                let mut phi = v_plane.dot(&u1).atan2(v_plane.dot(&u0));
                if phi < 0.0 {
                    phi += std::f64::consts::TAU;
                }
                let end = |a: f64| centre_m + (u0 * a.cos() + u1 * a.sin()) * radius;
                if (0.0..=angle_rad).contains(&phi) {
                    // u0 cos φ + u1 sin φ is the in-plane direction itself: no trigonometry.
                    let r_plane = v_plane.norm();
                    if r_plane > 0.0 {
                        centre_m + v_plane * (radius / r_plane)
                    } else {
                        end(phi)
                    }
                } else {
                    let (a, b) = (end(0.0), end(angle_rad));
                    if (p - a).norm() <= (p - b).norm() {
                        a
                    } else {
                        b
                    }
                }
            }
        }
    }
}

/// The pipe's bore: its centre line and radius.
#[derive(Debug, Clone, PartialEq)]
pub struct Bore {
    /// Pieces of the centre line, entrance first.
    pub pieces: Vec<CentrePiece>,
    /// Inner radius D/2, m.
    pub radius_m: f64,
}

impl Bore {
    /// Distance of `p` from the centre line and the unit direction from the line to `p`.
    pub fn radial(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let mut best = (f64::INFINITY, Vector3::zeros());
        for piece in &self.pieces {
            let q = piece.nearest(p);
            let d = (p - q).norm();
            if d < best.0 {
                best = (
                    d,
                    if d > 0.0 {
                        (p - q) / d
                    } else {
                        Vector3::zeros()
                    },
                );
            }
        }
        best
    }

    /// How far a wheel (centre `centre_m`, unit axle `axle`, radius `radius_m`, rim edges at
    /// ±`rim_offset_m` along the axle) reaches beyond the bore's wall, m (negative: clearance).
    /// The rim circles are sampled every 5°, which is exact to 0.4 % of the radius.
    pub fn wheel_penetration_m(
        &self,
        centre_m: &Vector3<f64>,
        axle: &Vector3<f64>,
        radius_m: f64,
        rim_offset_m: f64,
    ) -> f64 {
        let a = axle.normalize();
        let e1 = a
            .cross(&if a.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            })
            .normalize();
        let e2 = a.cross(&e1);
        let mut worst = f64::NEG_INFINITY;
        // The rim's directions once for both edges (144 points a wheel: the simulator's ground
        // truth takes this every tick for every wheel).
        let mut rim = [Vector3::zeros(); 72];
        for (k, d) in rim.iter_mut().enumerate() {
            let (sin, cos) = (k as f64 * std::f64::consts::TAU / 72.0).sin_cos();
            *d = (e1 * cos + e2 * sin) * radius_m;
        }
        // Only the pieces that can be nearest to some rim point: every rim point is within
        // `reach` of the centre, so a piece further than the nearest one's distance plus twice
        // that is nearer to none of them (the distances taken are the same, so is the result).
        let reach = radius_m + rim_offset_m.abs();
        let centre_distance = |piece: &CentrePiece| (centre_m - piece.nearest(centre_m)).norm();
        let nearest = self
            .pieces
            .iter()
            .map(centre_distance)
            .fold(f64::INFINITY, f64::min);
        let bound = nearest + 2.0 * reach + 1e-9;
        // Bit i: piece i is a candidate (pieces past the 64th always are).
        let mut candidates = 0u64;
        for (i, piece) in self.pieces.iter().enumerate().take(64) {
            if centre_distance(piece) <= bound {
                candidates |= 1 << i;
            }
        }
        for side in [-1.0, 1.0] {
            let c = centre_m + a * (side * rim_offset_m);
            for d in &rim {
                let p = c + d;
                let mut radial = f64::INFINITY;
                for (i, piece) in self.pieces.iter().enumerate() {
                    if i >= 64 || candidates & (1 << i) != 0 {
                        radial = radial.min((p - piece.nearest(&p)).norm());
                    }
                }
                worst = worst.max(radial - self.radius_m);
            }
        }
        worst
    }
}

/// What curve design produces from a route.
#[derive(Debug, Clone)]
pub struct DesignedRoute {
    /// The target curve in the body frame, placed in the world (s = 0 at the route's entrance).
    pub curve: Curve,
    /// The pipe's centre line with the robot's roll (the curve in centre mode; for placement).
    pub centre_curve: Curve,
    /// The contact line (equal to `curve` in wall mode).
    pub contact_curve: Curve,
    /// How far the contact line lies from `curve` along −e_y, m: 0 in wall mode, the anti-slip
    /// geometry's contact offset D_eff/2 − r in centre mode.
    pub curve_contact_offset_m: f64,
    /// Curved regions to pass, in curve s, merged where closer than `merge_gap_m`.
    pub regions: Regions,
    /// Regions closer than this are passed as one, m (4l + (m − 1) L_min; see the scheduler).
    pub merge_gap_m: f64,
    /// Arc of the route's end on the curve, m.
    pub end_s_m: f64,
    /// For each fitting, the curve arc at which it ends, m.
    pub fitting_end_s_m: Vec<f64>,
    /// The anti-slip geometry for this pipe.
    pub anti_slip: AntiSlip,
    /// The bore, for checking that the body stays inside it.
    pub bore: Bore,
}

impl DesignedRoute {
    /// Where the wheels meet the pipe relative to `curve` (the on-curve fit's input).
    pub fn contact(&self) -> crate::geometry::Contact {
        crate::geometry::Contact {
            offset_m: self.curve_contact_offset_m,
            axle_radius_m: self.anti_slip.contact_offset_m,
        }
    }
}

impl Route {
    /// The paper's case 1: a 2 m horizontal VU 200 pipe (D = 203 mm), a VUDL200 90° elbow up
    /// (centreline radius not published: 150 mm), a 2 m vertical pipe; robot not rolled, curve
    /// along the wall, 3 mm press margin. A fixture for benchmarks and tests.
    pub fn paper_case1() -> Route {
        Route {
            inner_diameter_m: 0.203,
            roll_rad: 0.0,
            curve_mode: CurveMode::Wall,
            press_margin_m: 0.003,
            heading_rad: 0.0,
            fittings: vec![
                Fitting::Straight { length_m: 2.0 },
                Fitting::Elbow {
                    angle_rad: std::f64::consts::FRAC_PI_2,
                    radius_m: 0.15,
                    direction_rad: 0.0,
                },
                Fitting::Straight { length_m: 2.0 },
            ],
        }
    }

    /// Checks the route; errors name the field as `route.fittings[k].name`. Besides signs and
    /// finiteness, every size is bounded where numbers stop meaning a pipe ([`MAX_ROUTE_M`],
    /// [`MAX_BEND_RADIUS_M`], [`MAX_BORE_M`]): a value that passes can be designed and run.
    pub fn validate(&self) -> Result<(), Error> {
        positive("route.inner_diameter_m", self.inner_diameter_m)?;
        at_most("route.inner_diameter_m", self.inner_diameter_m, MAX_BORE_M)?;
        non_negative("route.press_margin_m", self.press_margin_m)?;
        at_most(
            "route.press_margin_m",
            self.press_margin_m,
            self.inner_diameter_m / 2.0,
        )?;
        for (name, v) in [
            ("route.roll_rad", self.roll_rad),
            ("route.heading_rad", self.heading_rad),
        ] {
            if !v.is_finite() {
                return Err(Error::param(name, v, "a finite angle"));
            }
        }
        if self.fittings.is_empty() {
            return Err(Error::param("route.fittings", 0.0, "at least one fitting"));
        }
        let radius = self.inner_diameter_m / 2.0;
        for (k, f) in self.fittings.iter().enumerate() {
            let field = |name: &str| format!("route.fittings[{k}].{name}");
            let bend_radius = |name: &str, v: f64| -> Result<(), Error> {
                if v.is_finite() && v > radius && v <= MAX_BEND_RADIUS_M {
                    Ok(())
                } else {
                    Err(Error::param(
                        field(name),
                        v,
                        format!("a radius > the pipe's inner radius {radius} m and <= {MAX_BEND_RADIUS_M} m"),
                    ))
                }
            };
            let angle = |name: &str, v: f64| -> Result<(), Error> {
                if v.is_finite() && v > 0.0 && v <= std::f64::consts::PI {
                    Ok(())
                } else {
                    Err(Error::param(field(name), v, "an angle in (0, π] rad"))
                }
            };
            let finite = |name: &str, v: f64| -> Result<(), Error> {
                if v.is_finite() {
                    Ok(())
                } else {
                    Err(Error::param(field(name), v, "a finite angle"))
                }
            };
            match *f {
                Fitting::Straight { length_m } => {
                    positive(&field("length_m"), length_m)?;
                }
                Fitting::Elbow {
                    angle_rad,
                    radius_m,
                    direction_rad,
                } => {
                    angle("angle_rad", angle_rad)?;
                    bend_radius("radius_m", radius_m)?;
                    finite("direction_rad", direction_rad)?;
                }
                Fitting::Tee {
                    outlet,
                    sweep_radius_m,
                    branch_angle_rad,
                    direction_rad,
                    run_length_m,
                } => {
                    match outlet {
                        TeeOutlet::Run => {
                            positive(&field("run_length_m"), run_length_m).map(|_| ())?
                        }
                        TeeOutlet::Branch => {
                            angle("branch_angle_rad", branch_angle_rad)?;
                            bend_radius("sweep_radius_m", sweep_radius_m)?;
                        }
                    }
                    finite("direction_rad", direction_rad)?;
                }
            }
        }
        // The whole route, straights and arcs, within what a tethered robot travels.
        let total: f64 = self
            .fittings
            .iter()
            .map(|f| match *f {
                Fitting::Straight { length_m } => length_m,
                Fitting::Elbow {
                    angle_rad,
                    radius_m,
                    ..
                } => angle_rad * radius_m,
                Fitting::Tee {
                    outlet: TeeOutlet::Run,
                    run_length_m,
                    ..
                } => run_length_m,
                Fitting::Tee {
                    branch_angle_rad,
                    sweep_radius_m,
                    ..
                } => branch_angle_rad * sweep_radius_m,
            })
            .sum();
        at_most("route.fittings (total length)", total, MAX_ROUTE_M)?;
        Ok(())
    }

    /// Designs the target curve for `robot` (see the module docs).
    pub fn design(&self, robot: &RobotParams) -> Result<DesignedRoute, Error> {
        robot.validate("robot")?;
        self.validate()?;
        let anti_slip = AntiSlip::new(robot, self.inner_diameter_m, self.press_margin_m)?;
        let d = anti_slip.contact_offset_m;
        let alpha = self.roll_rad;

        // Pipe frame (t, a, b) as world columns, and the centre point.
        let mut frame = Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading_rad);
        let mut centre = Vector3::zeros();
        let mut centre_segs: Vec<Segment> = Vec::new();
        let mut contact_segs: Vec<Segment> = Vec::new();
        let mut pieces = Vec::new();
        let mut raw_regions: Vec<Region> = Vec::new();
        let mut fitting_end_s_m = Vec::new();
        let mut s_curve = 0.0;
        let wall = self.curve_mode == CurveMode::Wall;

        for (k, f) in self.fittings.iter().enumerate() {
            let (straight, bend) = match *f {
                Fitting::Straight { length_m } => (Some(length_m), None),
                Fitting::Elbow {
                    angle_rad,
                    radius_m,
                    direction_rad,
                } => (None, Some((angle_rad, radius_m, direction_rad))),
                Fitting::Tee {
                    outlet: TeeOutlet::Run,
                    run_length_m,
                    ..
                } => (Some(run_length_m), None),
                Fitting::Tee {
                    outlet: TeeOutlet::Branch,
                    sweep_radius_m,
                    branch_angle_rad,
                    direction_rad,
                    ..
                } => (
                    None,
                    Some((branch_angle_rad, sweep_radius_m, direction_rad)),
                ),
            };
            if let Some(length_m) = straight {
                let t = frame * Vector3::x();
                pieces.push(CentrePiece::Line {
                    start_m: centre,
                    direction: t,
                    length_m,
                });
                centre += t * length_m;
                centre_segs.push(Segment::straight(length_m));
                contact_segs.push(Segment::straight(length_m));
                s_curve += length_m;
            }
            if let Some((theta, radius, phi)) = bend {
                let n_p = (alpha - phi).sin();
                let n_y = (alpha - phi).cos();
                let contact_radius = radius + d * n_y;
                if contact_radius <= 0.0 {
                    return Err(Error::param(
                        format!("route.fittings[{k}].radius_m"),
                        radius,
                        format!("a radius > {d} m so that the contact line exists on the inside of the bend"),
                    ));
                }
                let seg = |r: f64| Segment {
                    length_m: theta * r,
                    kappa_p_per_m: -n_y / r,
                    kappa_y_per_m: n_p / r,
                };
                centre_segs.push(seg(radius));
                contact_segs.push(seg(contact_radius));
                let along = if wall {
                    theta * contact_radius
                } else {
                    theta * radius
                };
                raw_regions.push(Region {
                    start_s_m: s_curve,
                    end_s_m: s_curve + along,
                });
                s_curve += along;
                // Pipe geometry: n in the world, the turn about w = t × n.
                let t = frame * Vector3::x();
                let n = frame * Vector3::new(0.0, -phi.sin(), phi.cos());
                let w = Unit::new_normalize(t.cross(&n));
                let bend_centre = centre + n * radius;
                pieces.push(CentrePiece::Arc {
                    centre_m: bend_centre,
                    axis: w.into_inner(),
                    start_offset_m: centre - bend_centre,
                    angle_rad: theta,
                });
                let turn = Rotation3::from_axis_angle(&w, theta);
                centre = bend_centre + turn * (centre - bend_centre);
                frame = turn * frame;
            }
            fitting_end_s_m.push(s_curve);
        }

        let body0 = Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading_rad)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), alpha);
        let centre_origin = Pose {
            position_m: Vector3::zeros(),
            rotation: body0,
        };
        let contact_origin = Pose {
            position_m: body0 * Vector3::new(0.0, 0.0, -d),
            rotation: body0,
        };
        let centre_curve = Curve::new(centre_origin, &centre_segs)?;
        let contact_curve = Curve::new(contact_origin, &contact_segs)?;
        let curve = if wall { contact_curve } else { centre_curve };
        if centre_segs.len() > MAX_SEGMENTS {
            return Err(Error::Capacity {
                what: "curve segments",
                needed: centre_segs.len(),
                capacity: MAX_SEGMENTS,
            });
        }

        let merge_gap_m =
            4.0 * robot.link_length_m + (robot.modules as f64 - 1.0) * anti_slip.l_min_m;
        let mut merged: Vec<Region> = Vec::new();
        for r in raw_regions {
            match merged.last_mut() {
                Some(last) if r.start_s_m - last.end_s_m < merge_gap_m => last.end_s_m = r.end_s_m,
                _ => merged.push(r),
            }
        }
        Ok(DesignedRoute {
            curve,
            centre_curve,
            contact_curve,
            curve_contact_offset_m: if wall { 0.0 } else { d },
            regions: Regions::new(&merged)?,
            merge_gap_m,
            end_s_m: s_curve,
            fitting_end_s_m,
            anti_slip,
            bore: Bore {
                pieces,
                radius_m: self.inner_diameter_m / 2.0,
            },
        })
    }
}

#[cfg(test)]
mod tests {

    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    #[test]
    fn sizes_beyond_a_pipe_are_refused_by_field() {
        let mut r = Route::paper_case1();
        if let Fitting::Elbow { radius_m, .. } = &mut r.fittings[1] {
            *radius_m = 1e308;
        }
        let e = r.validate().unwrap_err().to_string();
        assert!(
            e.contains("route.fittings[1].radius_m") && e.contains("<= 100"),
            "{e}"
        );
        let mut r = Route::paper_case1();
        r.fittings[0] = Fitting::Straight { length_m: 999.0 };
        let e = r.validate().unwrap_err().to_string();
        assert!(e.contains("total length"), "{e}");
        let mut r = Route::paper_case1();
        r.inner_diameter_m = 1e9;
        assert!(r
            .validate()
            .unwrap_err()
            .to_string()
            .contains("route.inner_diameter_m"));
        // What the bound's comment says: at the largest radius a link's chord stays within
        // 10 µm of the arc (its sagitta l²/8R).
        let l = RobotParams::default().link_length_m;
        let sagitta = l * l / (8.0 * MAX_BEND_RADIUS_M);
        assert!((sagitta - 9.68e-6).abs() < 1e-8, "{sagitta}");
    }

    fn case1(roll: f64, mode: CurveMode) -> Route {
        Route {
            inner_diameter_m: 0.203,
            roll_rad: roll,
            curve_mode: mode,
            press_margin_m: 0.003,
            heading_rad: 0.0,
            fittings: vec![
                Fitting::Straight { length_m: 2.0 },
                Fitting::Elbow {
                    angle_rad: FRAC_PI_2,
                    radius_m: 0.15,
                    direction_rad: 0.0,
                },
                Fitting::Straight { length_m: 2.0 },
            ],
        }
    }

    #[test]
    fn the_curve_tracks_the_pipe_for_every_roll_and_mode() {
        let robot = RobotParams::default();
        for roll in [0.0, -FRAC_PI_4, -FRAC_PI_2, 1.0] {
            for mode in [CurveMode::Wall, CurveMode::Centre] {
                let d = case1(roll, mode).design(&robot).unwrap();
                let offset = if mode == CurveMode::Wall {
                    d.anti_slip.contact_offset_m
                } else {
                    0.0
                };
                // At the end of every fitting the curve is at `offset` from the axis, on the
                // body's −e_y side, and heads along the pipe.
                for &s in &d.fitting_end_s_m {
                    let pose = d.curve.pose_at(s);
                    let (rho, dir) = d.bore.radial(&pose.position_m);
                    assert_relative_eq!(rho, offset, epsilon = 1e-9);
                    if offset > 0.0 {
                        assert_relative_eq!(dir, -(pose.rotation * Vector3::z()), epsilon = 1e-9);
                    }
                }
                // The vertical pipe's axis: x = 2.15, y = 0, z from 0.15 up.
                let end = d.curve.pose_at(d.end_s_m);
                assert_relative_eq!(end.rotation * Vector3::x(), Vector3::z(), epsilon = 1e-9);
                let c = d.bore.pieces.last().unwrap().nearest(&end.position_m);
                assert_relative_eq!(c, Vector3::new(2.15, 0.0, 2.15), epsilon = 1e-9);
                // Every point of the curve stays at the same distance from the axis.
                let mut s = 0.0;
                while s < d.end_s_m {
                    let (rho, _) = d.bore.radial(&d.curve.pose_at(s).position_m);
                    assert!(
                        (rho - offset).abs() < 1e-9,
                        "roll {roll} {mode:?} s {s}: rho {rho}"
                    );
                    s += 0.01;
                }
            }
        }
    }

    #[test]
    fn case1_uses_pitch_and_case4_uses_yaw() {
        let robot = RobotParams::default();
        let c1 = case1(0.0, CurveMode::Wall).design(&robot).unwrap();
        let bend = c1.curve.segments()[1];
        assert!(bend.kappa_p_per_m < 0.0 && bend.kappa_y_per_m.abs() < 1e-12);
        // Wall mode, elbow up, unrolled: the contact line is on the outside of the bend.
        assert_relative_eq!(bend.kappa_p_per_m, -1.0 / (0.15 + 0.064), epsilon = 1e-12);
        let c4 = case1(-FRAC_PI_2, CurveMode::Wall).design(&robot).unwrap();
        let bend = c4.curve.segments()[1];
        assert!(bend.kappa_p_per_m.abs() < 1e-12);
        assert_relative_eq!(bend.kappa_y_per_m, -1.0 / 0.15, epsilon = 1e-12);
    }

    #[test]
    fn close_bends_merge_into_one_region() {
        let robot = RobotParams::default();
        let mut r = case1(0.0, CurveMode::Wall);
        r.fittings = vec![
            Fitting::Straight { length_m: 2.0 },
            Fitting::Elbow {
                angle_rad: FRAC_PI_2,
                radius_m: 0.15,
                direction_rad: 0.0,
            },
            Fitting::Straight { length_m: 0.3 },
            Fitting::Elbow {
                angle_rad: FRAC_PI_2,
                radius_m: 0.15,
                direction_rad: FRAC_PI_2,
            },
            Fitting::Straight { length_m: 2.5 },
            Fitting::Elbow {
                angle_rad: FRAC_PI_2,
                radius_m: 0.15,
                direction_rad: FRAC_PI_2,
            },
            Fitting::Straight { length_m: 2.0 },
        ];
        let d = r.design(&robot).unwrap();
        assert_eq!(d.regions.as_slice().len(), 2);
        assert_relative_eq!(d.regions.as_slice()[0].start_s_m, 2.0);
    }

    #[test]
    fn bad_fittings_are_named() {
        let robot = RobotParams::default();
        let mut r = case1(0.0, CurveMode::Wall);
        r.fittings[1] = Fitting::Elbow {
            angle_rad: 4.0,
            radius_m: 0.15,
            direction_rad: 0.0,
        };
        let e = r.design(&robot).unwrap_err();
        assert!(e.to_string().contains("route.fittings[1].angle_rad"), "{e}");
        r.fittings[1] = Fitting::Elbow {
            angle_rad: 1.0,
            radius_m: 0.05,
            direction_rad: 0.0,
        };
        assert!(r
            .design(&robot)
            .unwrap_err()
            .to_string()
            .contains("route.fittings[1].radius_m"));
        r.fittings.clear();
        assert!(r
            .design(&robot)
            .unwrap_err()
            .to_string()
            .contains("route.fittings"));
    }
}
