//! What Foxglove (or Lichtblick) shows of a run. The stack's own topics are JSON that Foxglove
//! can only plot; this crate turns them into Foxglove's own schemas (`foxglove.FrameTransforms`,
//! `foxglove.SceneUpdate`, protobuf, from the official `foxglove` crate) so that its 3-D panel
//! shows the robot in the pipe with no configuration. The logger writes them into every log
//! beside the stack's channels, and `pipesnake-foxglove` serves the same to a live Foxglove: both
//! feed a [`Scene`] the messages they receive and write what it gives back.
//!
//! # Frames
//! `pipe` is the world frame of the route (`pipesnake_control::route`: x along the first
//! straight unless the route has a heading, z up). Each posture is a tree of the 2n links,
//! `<tree>/link1` … `<tree>/link<2n>`, with `<tree>` = `present` (the servos' reported angles) or
//! `target` (the joint targets of the same tick). A link's frame has its origin at the link's
//! front joint (link 1: the head tip), the link along −x, the pitch axis e_p along y and the yaw
//! axis e_y along z (the crate's joint convention, `pipesnake_control::fk`). Link 1 hangs from
//! `pipe` where the posture is placed on the curve (`fk::place_on_curve`: the braced modules on
//! the contact line at the plan's arcs — a real robot knows no better); link k hangs from link
//! k − 1 at (−l, 0, 0), turned about z by yaw joint k/2 (k even) or about y by pitch joint
//! (k − 1)/2 (k odd), so each transform is one joint. Axle i is at the rear end of link 2i.
//!
//! # Topics
//! - [`TF_TOPIC`]: both trees, once per tick (each joint-targets message).
//! - [`ROBOT_TOPIC`]: the links (boxes) and wheels (cylinders) as entities locked to their link
//!   frames; the present posture's wheels coloured by their module's mode ([`mode_color`]), the
//!   target posture translucent. Sent when a mode changes and every [`REPEAT_NS`].
//! - [`PIPE_TOPIC`]: one entity per fitting of the scenario's route (its bore as a translucent
//!   tube and its centre line) and the target curve; sent when the curve changes and every
//!   [`REPEAT_NS`], so that a viewer that seeks into a log has it within a second.
//! - [`TRUTH_TOPIC`]: what a plant knows (ground truth): the axles where the plant has them, and
//!   the wall's normal force on each wheel pair as an arrow (physics plant only), every tick.
//!
//! Times: every stamp is the source message's `header.stamp_ns` (CLOCK_MONOTONIC, like the log's
//! `log_time`), so Foxglove's transforms line up with the stack's own channels.

#![warn(missing_docs)]

pub mod urdf;

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    KeyValuePair, LinePrimitive, Point3, Pose as FxPose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, Timestamp, TriangleListPrimitive, Vector3 as FxVector3,
};
use foxglove::Encode;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use pipesnake_control::curve::Curve;
use pipesnake_control::fk::place_on_curve;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CentrePiece, DesignedRoute, Fitting};
use pipesnake_control::scheduler::Mode;
use pipesnake_servo::PlanRing;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{ConfigError, PhysicsConfig, StackConfig};
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoState, TargetCurve};
use pipesnake_types::scenario::Scenario;

/// Both posture trees, once per tick.
pub const TF_TOPIC: &str = "/tf";
/// The robot's links and wheels.
pub const ROBOT_TOPIC: &str = "/scene/robot";
/// The pipe and the target curve.
pub const PIPE_TOPIC: &str = "/scene/pipe";
/// Ground truth: axles and contact forces.
pub const TRUTH_TOPIC: &str = "/scene/truth";
/// Every topic this crate writes, with its schema name.
pub const TOPICS: [(&str, &str); 4] = [
    (TF_TOPIC, "foxglove.FrameTransforms"),
    (ROBOT_TOPIC, "foxglove.SceneUpdate"),
    (PIPE_TOPIC, "foxglove.SceneUpdate"),
    (TRUTH_TOPIC, "foxglove.SceneUpdate"),
];
/// The root frame.
pub const PIPE_FRAME: &str = "pipe";
/// The robot and the pipe are sent again after this long without a change, ns.
pub const REPEAT_NS: u64 = 1_000_000_000;
/// Length of a contact-force arrow per newton, m/N (50 N: 5 cm).
pub const ARROW_M_PER_N: f64 = 0.001;

/// Which posture a frame tree shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tree {
    /// The servos' reported angles.
    Present,
    /// The joint targets.
    Target,
}

impl Tree {
    /// The trees' frame prefix.
    pub fn name(self) -> &'static str {
        match self {
            Tree::Present => "present",
            Tree::Target => "target",
        }
    }
}

/// The frame of link `k` (1-based) of `tree`.
pub fn link_frame(tree: Tree, k: usize) -> String {
    format!("{}/link{k}", tree.name())
}

/// The body's shape as drawn: the links as boxes, the wheels as cylinders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Units n.
    pub units: usize,
    /// Link length l, m.
    pub link_length_m: f64,
    /// Link box across (along e_p) and high (along e_y), m.
    pub link_width_m: f64,
    /// Link box height, m.
    pub link_height_m: f64,
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Wheel width, m.
    pub wheel_width_m: f64,
    /// A wheel's centre from the mid-plane along e_p, m (its outer rim edge at
    /// [`PhysicsConfig::rim_offset_m`]).
    pub wheel_offset_m: f64,
    /// Mass of each link, kg (the robot's mass less the wheels', shared equally).
    pub link_mass_kg: f64,
    /// Mass of each wheel, kg.
    pub wheel_mass_kg: f64,
}

impl Geometry {
    /// The body of `robot` with the plant's link and wheel sizes (`[physics]`, the one place
    /// the stack describes them).
    pub fn of(robot: &RobotParams, physics: &PhysicsConfig) -> Geometry {
        let units = robot.units();
        let wheels_kg = physics.wheel_mass_kg * 2.0 * units as f64;
        Geometry {
            units,
            link_length_m: robot.link_length_m,
            link_width_m: physics.link_width_m,
            link_height_m: physics.link_height_m,
            wheel_radius_m: robot.wheel_radius_m,
            wheel_width_m: physics.wheel_width_m,
            wheel_offset_m: physics.rim_offset_m(robot) - physics.wheel_width_m / 2.0,
            link_mass_kg: ((robot.mass_kg - wheels_kg) / (2 * units) as f64).max(0.0),
            wheel_mass_kg: physics.wheel_mass_kg,
        }
    }

    /// The active wheel's side of axle `i` (1-based) along e_p: +1 for odd units, −1 for even
    /// (the paper's alternating sides; the plant's model has the same).
    pub fn active_side(i: usize) -> f64 {
        if i % 2 == 1 {
            1.0
        } else {
            -1.0
        }
    }
}

/// The colour of a wheel in a module of mode `mode`: anti-slip orange, extending yellow,
/// normal green, contracting purple.
pub fn mode_color(mode: Mode) -> Color {
    let (r, g, b) = match mode {
        Mode::AntiSlip => (0.95, 0.55, 0.10),
        Mode::Extending => (0.95, 0.85, 0.10),
        Mode::Normal => (0.20, 0.75, 0.30),
        Mode::Contracting => (0.60, 0.35, 0.85),
    };
    Color { r, g, b, a: 1.0 }
}

/// The module whose colour axle `a` (0-based) takes: its own for a middle axle, and for an axle
/// two modules share, the module it leads (the one behind it).
pub fn module_of_axle(a: usize, modules: usize) -> usize {
    (a / 2).min(modules.saturating_sub(1))
}

/// One message for Foxglove.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// On [`TF_TOPIC`].
    Frames(FrameTransforms),
    /// On [`ROBOT_TOPIC`].
    Robot(SceneUpdate),
    /// On [`PIPE_TOPIC`].
    Pipe(SceneUpdate),
    /// On [`TRUTH_TOPIC`].
    Truth(SceneUpdate),
}

impl Out {
    /// Its topic.
    pub fn topic(&self) -> &'static str {
        match self {
            Out::Frames(_) => TF_TOPIC,
            Out::Robot(_) => ROBOT_TOPIC,
            Out::Pipe(_) => PIPE_TOPIC,
            Out::Truth(_) => TRUTH_TOPIC,
        }
    }

    /// Its stamp (the stamp of the message it was made from), ns.
    pub fn stamp_ns(&self) -> u64 {
        let t = match self {
            Out::Frames(f) => f.transforms.first().and_then(|t| t.timestamp),
            Out::Robot(u) | Out::Pipe(u) | Out::Truth(u) => {
                u.entities.first().and_then(|e| e.timestamp)
            }
        };
        t.map_or(0, |t| t.total_nanos())
    }

    /// Appends its protobuf encoding to `buf`.
    pub fn encode(&self, buf: &mut Vec<u8>) -> Result<(), String> {
        let r = match self {
            Out::Frames(m) => m.encode(buf),
            Out::Robot(m) | Out::Pipe(m) | Out::Truth(m) => m.encode(buf),
        };
        r.map_err(|e| format!("encoding {}: {e}", self.topic()))
    }
}

/// The schema of `topic` (one of [`TOPICS`]): name, encoding, data.
pub fn schema_of(topic: &str) -> Option<foxglove::Schema> {
    if topic == TF_TOPIC {
        FrameTransforms::get_schema()
    } else if TOPICS.iter().any(|(t, _)| *t == topic) {
        SceneUpdate::get_schema()
    } else {
        None
    }
}

/// Builds Foxglove's messages from the stack's: feed it every message taken in (`take_*`), and
/// collect what it gives back.
pub struct Scene {
    geometry: Geometry,
    designed: Option<DesignedRoute>,
    route: Vec<Fitting>,
    robot: RobotParams,
    plans: PlanRing,
    curve: Option<(u32, Curve, f64, f64)>,
    servo: Option<ServoState>,
    last_modes: Option<Vec<u8>>,
    robot_sent_ns: Option<u64>,
    pipe_sent: Option<(u64, u32)>,
}

impl Scene {
    /// A scene of `robot` (with the plant's part sizes from `physics`) in the pipe of `designed`
    /// (`route` its fittings; none: no pipe is drawn, only the curve).
    pub fn new(
        robot: RobotParams,
        physics: &PhysicsConfig,
        designed: Option<DesignedRoute>,
        route: Vec<Fitting>,
    ) -> Scene {
        Scene {
            geometry: Geometry::of(&robot, physics),
            designed,
            route,
            robot,
            plans: PlanRing::default(),
            curve: None,
            servo: None,
            last_modes: None,
            robot_sent_ns: None,
            pipe_sent: None,
        }
    }

    /// The scene of a stack config: its scenario's robot and route, if it names one.
    pub fn of(config: &StackConfig) -> Result<Scene, ConfigError> {
        Ok(match &config.scenario {
            Some(path) => {
                let s = Scenario::load(path, &config.robot)?;
                Scene::new(
                    s.robot,
                    &config.physics,
                    Some(s.designed),
                    s.scenario.route.fittings.clone(),
                )
            }
            None => Scene::new(config.robot.clone(), &config.physics, None, Vec::new()),
        })
    }

    /// The body's shape.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// Takes a plan in.
    pub fn take_plan(&mut self, plan: &Plan) {
        self.plans.observe(plan);
    }

    /// Takes a curve in; a curve that does not decode is ignored (the stack refuses it too).
    pub fn take_curve(&mut self, curve: &TargetCurve) {
        if let Ok((c, _)) = curve.to_control() {
            self.curve = Some((curve.version, c, curve.contact_offset_m, curve.end_s_m));
        }
    }

    /// Takes a servo state in (the present posture of the next frames).
    pub fn take_servo(&mut self, servo: &ServoState) {
        if servo.units as usize == self.geometry.units {
            self.servo = Some(*servo);
        }
    }

    /// The frames of the tick of `targets`, and the robot and the pipe where they are due.
    pub fn take_targets(&mut self, targets: &JointTargets, out: &mut Vec<Out>) {
        let n = self.geometry.units;
        let stamp_ns = targets.header.stamp_ns;
        let Some(plan) = self.plans.of(targets.header.tick) else {
            return;
        };
        let Ok(control_plan) = plan.to_control() else {
            return;
        };
        if let Some(pipe) = self.pipe_due(stamp_ns) {
            out.push(Out::Pipe(pipe));
        }
        let Some((_, curve, offset_m, _)) = &self.curve else {
            return;
        };
        if targets.units as usize != n {
            return;
        }
        let mut transforms = Vec::with_capacity(4 * n);
        let mut tree = |tree: Tree, yaw: &[f64], pitch: &[f64]| {
            let body = place_on_curve(yaw, pitch, &control_plan, curve, *offset_m, &self.robot);
            tree_transforms(
                tree,
                &body.head_m,
                &body.link[0],
                yaw,
                pitch,
                self.geometry.link_length_m,
                stamp_ns,
                &mut transforms,
            );
        };
        if let Some(s) = &self.servo {
            let yaw: Vec<f64> = s.yaw[..n].iter().map(|r| r.position_rad).collect();
            let pitch: Vec<f64> = s.pitch[..n - 1].iter().map(|r| r.position_rad).collect();
            tree(Tree::Present, &yaw, &pitch);
        }
        tree(
            Tree::Target,
            &targets.yaw_rad[..n],
            &targets.pitch_rad[..n - 1],
        );
        out.push(Out::Frames(FrameTransforms { transforms }));
        let modes = plan.mode[..plan.modules as usize].to_vec();
        let due = self.last_modes.as_ref() != Some(&modes)
            || self
                .robot_sent_ns
                .is_none_or(|t| stamp_ns.saturating_sub(t) >= REPEAT_NS);
        if due {
            out.push(Out::Robot(robot_update(
                &self.geometry,
                &control_plan.mode[..control_plan.modules],
                stamp_ns,
            )));
            self.last_modes = Some(modes);
            self.robot_sent_ns = Some(stamp_ns);
        }
    }

    /// The plant's axles and contact forces.
    pub fn take_truth(&mut self, truth: &GroundTruth, out: &mut Vec<Out>) {
        let n = (truth.units as usize).min(self.geometry.units);
        let stamp = timestamp(truth.header.stamp_ns);
        let mut axles = SceneEntity {
            timestamp: Some(stamp),
            frame_id: PIPE_FRAME.into(),
            id: "truth/axles".into(),
            ..Default::default()
        };
        for a in &truth.axle_m[..n] {
            axles.spheres.push(SpherePrimitive {
                pose: Some(pose(&Vector3::from(*a), &Rotation3::identity())),
                size: Some(FxVector3 {
                    x: 0.016,
                    y: 0.016,
                    z: 0.016,
                }),
                color: Some(Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 0.9,
                }),
            });
        }
        let mut forces = SceneEntity {
            timestamp: Some(stamp),
            frame_id: PIPE_FRAME.into(),
            id: "truth/contact_forces".into(),
            ..Default::default()
        };
        if truth.plant == Backend::Physics as u8 {
            if let Some(d) = &self.designed {
                for (a, f) in truth.axle_m[..n].iter().zip(&truth.contact_force_n[..n]) {
                    if *f > 0.0 {
                        forces.arrows.push(force_arrow(
                            &d.bore,
                            &Vector3::from(*a),
                            *f,
                            &self.geometry,
                        ));
                    }
                }
            }
        }
        out.push(Out::Truth(SceneUpdate {
            deletions: vec![],
            entities: vec![axles, forces],
        }));
    }

    fn pipe_due(&mut self, stamp_ns: u64) -> Option<SceneUpdate> {
        let version = self.curve.as_ref().map_or(0, |c| c.0);
        let due = match self.pipe_sent {
            None => true,
            Some((t, v)) => v != version || stamp_ns.saturating_sub(t) >= REPEAT_NS,
        };
        if !due {
            return None;
        }
        self.pipe_sent = Some((stamp_ns, version));
        Some(pipe_update(
            self.designed.as_ref(),
            &self.route,
            self.curve.as_ref().map(|(_, c, _, end)| (c, *end)),
            stamp_ns,
        ))
    }
}

/// The foxglove timestamp of a stamp, ns.
pub fn timestamp(stamp_ns: u64) -> Timestamp {
    Timestamp::new(
        (stamp_ns / 1_000_000_000) as u32,
        (stamp_ns % 1_000_000_000) as u32,
    )
}

fn quaternion(r: &Rotation3<f64>) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(r);
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn vector(v: &Vector3<f64>) -> FxVector3 {
    FxVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn point(v: &Vector3<f64>) -> Point3 {
    Point3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn pose(p: &Vector3<f64>, r: &Rotation3<f64>) -> FxPose {
    FxPose {
        position: Some(vector(p)),
        orientation: Some(quaternion(r)),
    }
}

/// The transforms of one posture tree: link 1 at `head_m` turned by `head_rotation` in the pipe
/// frame, every other link on its joint (module doc), appended to `out`.
#[allow(clippy::too_many_arguments)]
pub fn tree_transforms(
    tree: Tree,
    head_m: &Vector3<f64>,
    head_rotation: &Rotation3<f64>,
    yaw_rad: &[f64],
    pitch_rad: &[f64],
    link_length_m: f64,
    stamp_ns: u64,
    out: &mut Vec<FrameTransform>,
) {
    let stamp = timestamp(stamp_ns);
    out.push(FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: PIPE_FRAME.into(),
        child_frame_id: link_frame(tree, 1),
        translation: Some(vector(head_m)),
        rotation: Some(quaternion(head_rotation)),
    });
    let links = 2 * yaw_rad.len();
    for k in 2..=links {
        let joint = if k % 2 == 0 {
            Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad[k / 2 - 1])
        } else {
            Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_rad[(k - 1) / 2 - 1])
        };
        out.push(FrameTransform {
            timestamp: Some(stamp),
            parent_frame_id: link_frame(tree, k - 1),
            child_frame_id: link_frame(tree, k),
            translation: Some(FxVector3 {
                x: -link_length_m,
                y: 0.0,
                z: 0.0,
            }),
            rotation: Some(quaternion(&joint)),
        });
    }
}

/// The links and wheels of both trees, locked to their frames; the present wheels coloured by
/// `modes` (one per module).
pub fn robot_update(g: &Geometry, modes: &[Mode], stamp_ns: u64) -> SceneUpdate {
    let l = g.link_length_m;
    let stamp = timestamp(stamp_ns);
    // A cylinder's axis is its z: turned onto y for a wheel on its axle.
    let wheel_turn = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let mut entities = Vec::with_capacity(4 * g.units);
    for tree in [Tree::Present, Tree::Target] {
        let (body, alpha) = match tree {
            Tree::Present => (
                Color {
                    r: 0.55,
                    g: 0.57,
                    b: 0.62,
                    a: 1.0,
                },
                1.0,
            ),
            Tree::Target => (
                Color {
                    r: 0.25,
                    g: 0.55,
                    b: 1.0,
                    a: 0.3,
                },
                0.3,
            ),
        };
        for k in 1..=2 * g.units {
            let mut e = SceneEntity {
                timestamp: Some(stamp),
                frame_id: link_frame(tree, k),
                id: link_frame(tree, k),
                frame_locked: true,
                ..Default::default()
            };
            e.cubes.push(CubePrimitive {
                pose: Some(pose(
                    &Vector3::new(-l / 2.0, 0.0, 0.0),
                    &Rotation3::identity(),
                )),
                size: Some(FxVector3 {
                    x: l,
                    y: g.link_width_m,
                    z: g.link_height_m,
                }),
                color: Some(body),
            });
            if k % 2 == 0 {
                let i = k / 2;
                let mode = modes
                    .get(module_of_axle(i - 1, modes.len()))
                    .copied()
                    .unwrap_or(Mode::AntiSlip);
                let c = mode_color(mode);
                let side = Geometry::active_side(i);
                for (y, active) in [(side, i > 1), (-side, false)] {
                    let shade = if active { 1.0 } else { 0.55 };
                    e.metadata.push(KeyValuePair {
                        key: format!("wheel{i}{}", if y == side { 'a' } else { 'p' }),
                        value: if active { "active" } else { "passive" }.into(),
                    });
                    e.cylinders.push(CylinderPrimitive {
                        pose: Some(pose(
                            &Vector3::new(-l, y * g.wheel_offset_m, 0.0),
                            &wheel_turn,
                        )),
                        size: Some(FxVector3 {
                            x: 2.0 * g.wheel_radius_m,
                            y: 2.0 * g.wheel_radius_m,
                            z: g.wheel_width_m,
                        }),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(Color {
                            r: c.r * shade,
                            g: c.g * shade,
                            b: c.b * shade,
                            a: alpha,
                        }),
                    });
                }
                e.metadata.push(KeyValuePair {
                    key: "mode".into(),
                    value: format!("{mode:?}"),
                });
            }
            entities.push(e);
        }
    }
    SceneUpdate {
        deletions: vec![],
        entities,
    }
}

/// Sides of the tube drawn for a bore.
pub const TUBE_SIDES: usize = 24;
/// Largest bend between two rings of a drawn elbow, rad (5°).
pub const TUBE_RING_ANGLE_RAD: f64 = 0.0873;

/// The centre-line points of a piece and the two unit vectors across it at each, for the rings
/// of its tube.
fn piece_rings(piece: &CentrePiece) -> Vec<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    match *piece {
        CentrePiece::Line {
            start_m,
            direction,
            length_m,
        } => {
            let helper = if direction.z.abs() < 0.9 {
                Vector3::z()
            } else {
                Vector3::x()
            };
            let e1 = direction.cross(&helper).normalize();
            let e2 = direction.cross(&e1);
            [0.0, length_m]
                .iter()
                .map(|t| (start_m + direction * *t, e1, e2))
                .collect()
        }
        CentrePiece::Arc {
            centre_m,
            axis,
            start_offset_m,
            angle_rad,
        } => {
            let radius = start_offset_m.norm();
            let u0 = start_offset_m / radius;
            let u1 = axis.cross(&u0);
            let k = (angle_rad / TUBE_RING_ANGLE_RAD).ceil().max(1.0) as usize;
            (0..=k)
                .map(|j| {
                    let a = angle_rad * j as f64 / k as f64;
                    let radial = u0 * a.cos() + u1 * a.sin();
                    (centre_m + radial * radius, radial, axis)
                })
                .collect()
        }
    }
}

fn fitting_name(f: &Fitting) -> String {
    match f {
        Fitting::Straight { length_m } => format!("straight {length_m} m"),
        Fitting::Elbow {
            angle_rad,
            radius_m,
            direction_rad,
        } => format!(
            "elbow {:.1}° of radius {radius_m} m toward {:.1}°",
            angle_rad.to_degrees(),
            direction_rad.to_degrees()
        ),
        Fitting::Tee {
            outlet,
            sweep_radius_m,
            ..
        } => format!("tee, {outlet:?} outlet (sweep radius {sweep_radius_m} m)"),
    }
}

/// The pipe: one entity per fitting (`pipe/fitting<k>`, 1-based: its bore as a translucent tube
/// and its centre line), and the target curve (`curve`, sampled every centimetre up to `end`).
pub fn pipe_update(
    designed: Option<&DesignedRoute>,
    route: &[Fitting],
    curve: Option<(&Curve, f64)>,
    stamp_ns: u64,
) -> SceneUpdate {
    let stamp = timestamp(stamp_ns);
    let mut entities = Vec::new();
    if let Some(d) = designed {
        let r = d.bore.radius_m;
        for (k, piece) in d.bore.pieces.iter().enumerate() {
            let rings = piece_rings(piece);
            let mut tube = TriangleListPrimitive {
                pose: Some(pose(&Vector3::zeros(), &Rotation3::identity())),
                color: Some(Color {
                    r: 0.72,
                    g: 0.74,
                    b: 0.80,
                    a: 0.25,
                }),
                ..Default::default()
            };
            for (c, e1, e2) in &rings {
                for s in 0..TUBE_SIDES {
                    let t = s as f64 * std::f64::consts::TAU / TUBE_SIDES as f64;
                    tube.points
                        .push(point(&(c + (e1 * t.cos() + e2 * t.sin()) * r)));
                }
            }
            for j in 0..rings.len() - 1 {
                for s in 0..TUBE_SIDES {
                    let a = (j * TUBE_SIDES + s) as u32;
                    let b = (j * TUBE_SIDES + (s + 1) % TUBE_SIDES) as u32;
                    let (c, d) = (a + TUBE_SIDES as u32, b + TUBE_SIDES as u32);
                    tube.indices.extend_from_slice(&[a, b, c, b, d, c]);
                }
            }
            let centre = LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                pose: Some(pose(&Vector3::zeros(), &Rotation3::identity())),
                thickness: 0.002,
                points: rings.iter().map(|(c, _, _)| point(c)).collect(),
                color: Some(Color {
                    r: 0.5,
                    g: 0.5,
                    b: 0.5,
                    a: 0.8,
                }),
                ..Default::default()
            };
            entities.push(SceneEntity {
                timestamp: Some(stamp),
                frame_id: PIPE_FRAME.into(),
                id: format!("pipe/fitting{}", k + 1),
                metadata: vec![KeyValuePair {
                    key: "fitting".into(),
                    value: route.get(k).map(fitting_name).unwrap_or_default(),
                }],
                triangles: vec![tube],
                lines: vec![centre],
                ..Default::default()
            });
        }
    }
    if let Some((c, end)) = curve {
        let k = (end / 0.01).ceil().max(1.0) as usize;
        let line = LinePrimitive {
            r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
            pose: Some(pose(&Vector3::zeros(), &Rotation3::identity())),
            thickness: 0.003,
            points: (0..=k)
                .map(|i| point(&c.pose_at(end * i as f64 / k as f64).position_m))
                .collect(),
            color: Some(Color {
                r: 0.1,
                g: 0.8,
                b: 0.3,
                a: 1.0,
            }),
            ..Default::default()
        };
        entities.push(SceneEntity {
            timestamp: Some(stamp),
            frame_id: PIPE_FRAME.into(),
            id: "curve".into(),
            lines: vec![line],
            ..Default::default()
        });
    }
    SceneUpdate {
        deletions: vec![],
        entities,
    }
}

/// The wall's force on the wheels of an axle at `axle_m`: an arrow from the wall (the side of
/// the bore the axle is nearest) toward the axis, `force_n` × [`ARROW_M_PER_N`] long.
fn force_arrow(
    bore: &pipesnake_control::route::Bore,
    axle_m: &Vector3<f64>,
    force_n: f64,
    g: &Geometry,
) -> ArrowPrimitive {
    let (_, outward) = bore.radial(axle_m);
    let inward = -outward;
    let tail = axle_m + outward * g.wheel_radius_m;
    let turn = Rotation3::rotation_between(&Vector3::x(), &inward)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI));
    let length = (force_n * ARROW_M_PER_N).max(0.005);
    ArrowPrimitive {
        pose: Some(pose(&tail, &turn)),
        shaft_length: length * 0.8,
        shaft_diameter: 0.004,
        head_length: length * 0.2,
        head_diameter: 0.01,
        color: Some(Color {
            r: 1.0,
            g: 0.2,
            b: 0.2,
            a: 1.0,
        }),
    }
}

#[cfg(test)]
mod tests;
