use super::*;
use approx::assert_relative_eq;
use nalgebra::Translation3;
use pipesnake_control::fk::Body;
use pipesnake_control::joints::joint_targets;
use pipesnake_control::route::Route;
use pipesnake_control::scheduler::{step, Operator, SchedulerParams};
use std::collections::HashMap;

/// A case-1 plan with module 1 in the bend (modes differ along the body), its joint targets,
/// its curve message and the route.
fn in_the_bend() -> (Plan, JointTargets, TargetCurve, DesignedRoute) {
    let robot = RobotParams::default();
    let d = Route::paper_case1().design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let mut plan = pipesnake_control::scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    while plan.mode[0] != Mode::Normal || plan.head_s_m < 2.3 {
        plan = step(&plan, &op, &d.regions, &p);
    }
    let mut msg = Plan::default();
    msg.set_from_control(&plan);
    msg.curve_version = 1;
    let mut targets = JointTargets::default();
    targets.set_from_control(&joint_targets(&d.curve, &plan, &robot));
    targets.header.tick = msg.header.tick;
    targets.header.stamp_ns = 5_000_000_000;
    let curve = TargetCurve::from_control(1, &d.curve, &d.regions, d.end_s_m, d.contact());
    (msg, targets, curve, d)
}

fn iso(t: &FrameTransform) -> nalgebra::Isometry3<f64> {
    let v = t.translation.unwrap();
    let q = t.rotation.unwrap();
    nalgebra::Isometry3::from_parts(
        Translation3::new(v.x, v.y, v.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// Every frame's pose in `pipe`, composed through its parents.
fn world_poses(ts: &[FrameTransform]) -> HashMap<String, nalgebra::Isometry3<f64>> {
    let by_child: HashMap<&str, &FrameTransform> =
        ts.iter().map(|t| (t.child_frame_id.as_str(), t)).collect();
    let mut out = HashMap::new();
    for t in ts {
        let mut pose = iso(t);
        let mut parent = t.parent_frame_id.as_str();
        while parent != PIPE_FRAME {
            let up = by_child[parent];
            pose = iso(up) * pose;
            parent = up.parent_frame_id.as_str();
        }
        out.insert(t.child_frame_id.clone(), pose);
    }
    out
}

#[test]
fn the_chain_of_transforms_is_forward_kinematics() {
    let (plan, targets, curve, d) = in_the_bend();
    let robot = RobotParams::default();
    let n = robot.units();
    let yaw = &targets.yaw_rad[..n];
    let pitch = &targets.pitch_rad[..n - 1];
    let body = place_on_curve(
        yaw,
        pitch,
        &plan.to_control().unwrap(),
        &d.curve,
        0.0,
        &robot,
    );
    let mut ts = vec![];
    tree_transforms(
        Tree::Target,
        &body.head_m,
        &body.link[0],
        yaw,
        pitch,
        robot.link_length_m,
        7,
        &mut ts,
    );
    assert_eq!(ts.len(), 2 * n);
    let poses = world_poses(&ts);
    let l = robot.link_length_m;
    for i in 1..=n {
        // Axle i at the rear end of link 2i, yaw joint i at the rear end of link 2i − 1.
        let axle = poses[&link_frame(Tree::Target, 2 * i)] * nalgebra::Point3::new(-l, 0.0, 0.0);
        assert_relative_eq!(axle.coords, body.axle_m[i - 1], epsilon = 1e-9);
        let joint =
            poses[&link_frame(Tree::Target, 2 * i - 1)] * nalgebra::Point3::new(-l, 0.0, 0.0);
        assert_relative_eq!(joint.coords, body.yaw_m[i - 1], epsilon = 1e-9);
        // And the link's own frame is the body's link frame.
        let r = poses[&link_frame(Tree::Target, 2 * i)]
            .rotation
            .to_rotation_matrix();
        assert_relative_eq!(r.matrix(), body.link[2 * i - 1].matrix(), epsilon = 1e-9);
    }
    // The body sits where the curve is: its braced rear axle on the contact line.
    let rear = body.axle_m[n - 1];
    let s = d.curve.nearest_arc(&rear, 0.5);
    assert!((d.curve.pose_at(s).position_m - rear).norm() < 1e-3);
    assert_eq!(curve.version, 1);
    // Unplaced, the same angles give the same shape.
    let free = Body::from_angles(yaw, pitch, l);
    let span = |b: &Body| (b.head_m - b.axle_m[n - 1]).norm();
    assert_relative_eq!(span(&free), span(&body), epsilon = 1e-9);
}

#[test]
fn the_scene_gives_both_trees_every_tick_and_the_robot_when_a_mode_changes() {
    let (plan, targets, curve, d) = in_the_bend();
    let robot = RobotParams::default();
    let n = robot.units();
    let route = Route::paper_case1().fittings;
    let mut scene = Scene::new(robot, &PhysicsConfig::default(), Some(d), route);
    let mut servo = ServoState {
        units: n as u32,
        ..Default::default()
    };
    for i in 0..n {
        servo.yaw[i].position_rad = targets.yaw_rad[i] * 0.9;
        if i + 1 < n {
            servo.pitch[i].position_rad = targets.pitch_rad[i] * 0.9;
        }
    }
    let mut out = vec![];
    // Without a curve there is nowhere to put the body: no frames (the pipe still comes).
    scene.take_plan(&plan);
    scene.take_targets(&targets, &mut out);
    assert!(out.iter().all(|o| !matches!(o, Out::Frames(_))));
    scene.take_curve(&curve);
    scene.take_servo(&servo);
    out.clear();
    scene.take_targets(&targets, &mut out);
    let frames: Vec<_> = out
        .iter()
        .filter_map(|o| match o {
            Out::Frames(f) => Some(f),
            _ => None,
        })
        .collect();
    assert_eq!(frames.len(), 1);
    assert_eq!(
        frames[0].transforms.len(),
        4 * n,
        "both trees, 2n links each"
    );
    let poses = world_poses(&frames[0].transforms);
    // The present posture differs from the target: the trees are not one computation twice.
    let tip = |t: Tree| poses[&link_frame(t, 2 * n)].translation.vector;
    assert!((tip(Tree::Present) - tip(Tree::Target)).norm() > 1e-3);
    let robot_updates = |out: &[Out]| out.iter().filter(|o| matches!(o, Out::Robot(_))).count();
    assert_eq!(robot_updates(&out), 1, "the robot with its first frames");
    // The next tick, same modes, 10 ms later: frames only.
    let mut next = targets;
    next.header.stamp_ns += 10_000_000;
    let mut p2 = plan;
    p2.header.tick = next.header.tick;
    scene.take_plan(&p2);
    out.clear();
    scene.take_targets(&next, &mut out);
    assert_eq!(robot_updates(&out), 0);
    assert!(!out.iter().any(|o| matches!(o, Out::Pipe(_))));
    // A mode changes: the robot again, the wheels of that module in the new colour.
    p2.mode[2] = Mode::Contracting as u8;
    scene.take_plan(&p2);
    out.clear();
    scene.take_targets(&next, &mut out);
    let Some(Out::Robot(update)) = out.iter().find(|o| matches!(o, Out::Robot(_))) else {
        panic!("no robot update after a mode change: {out:?}");
    };
    // Module 3 (index 2) leads axles 5 and 6 (1-based; its middle axle is 6).
    let wheel_colour = |i: usize| {
        let e = update
            .entities
            .iter()
            .find(|e| e.id == link_frame(Tree::Present, 2 * i))
            .unwrap();
        e.cylinders[0].color.unwrap()
    };
    assert_eq!(wheel_colour(6), mode_color(Mode::Contracting));
    assert_eq!(wheel_colour(5), mode_color(Mode::Contracting));
    assert_ne!(wheel_colour(8), mode_color(Mode::Contracting));
    // A second later: the pipe again (for a viewer seeking into the log).
    next.header.stamp_ns += REPEAT_NS;
    out.clear();
    scene.take_targets(&next, &mut out);
    assert!(out.iter().any(|o| matches!(o, Out::Pipe(_))));
    assert!(out.iter().any(|o| matches!(o, Out::Robot(_))));
}

#[test]
fn the_pipe_is_one_tube_per_fitting_on_the_bore() {
    let robot = RobotParams::default();
    let route = Route::paper_case1();
    let d = route.design(&robot).unwrap();
    let u = pipe_update(Some(&d), &route.fittings, Some((&d.curve, d.end_s_m)), 1);
    let fittings: Vec<_> = u
        .entities
        .iter()
        .filter(|e| e.id.starts_with("pipe/fitting"))
        .collect();
    assert_eq!(fittings.len(), route.fittings.len());
    for e in &fittings {
        let t = &e.triangles[0];
        assert_eq!(t.indices.len() % 3, 0);
        assert!(t.indices.iter().all(|i| (*i as usize) < t.points.len()));
        for p in &t.points {
            let (r, _) = d.bore.radial(&Vector3::new(p.x, p.y, p.z));
            assert!(
                (r - d.bore.radius_m).abs() < 1e-9,
                "{}: a tube point {r} m from the axis",
                e.id
            );
        }
    }
    assert!(fittings[1].metadata[0].value.starts_with("elbow 90.0°"));
    // The curve: on the designed curve, end to end.
    let c = u.entities.iter().find(|e| e.id == "curve").unwrap();
    let pts = &c.lines[0].points;
    let last = pts.last().unwrap();
    let end = d.curve.pose_at(d.end_s_m).position_m;
    assert_relative_eq!(Vector3::new(last.x, last.y, last.z), end, epsilon = 1e-9);
}

#[test]
fn contact_forces_point_from_the_wall_into_the_pipe() {
    let (_, _, _, d) = in_the_bend();
    let robot = RobotParams::default();
    let n = robot.units();
    let route = Route::paper_case1().fittings;
    let mut scene = Scene::new(robot, &PhysicsConfig::default(), Some(d.clone()), route);
    let mut truth = GroundTruth {
        units: n as u32,
        plant: Backend::Physics as u8,
        ..Default::default()
    };
    // An axle near the floor of the first straight, pressed with 40 N.
    truth.axle_m[3] = [0.5, 0.0, -0.06];
    truth.contact_force_n[3] = 40.0;
    let mut out = vec![];
    scene.take_truth(&truth, &mut out);
    let Some(Out::Truth(u)) = out.first() else {
        panic!("{out:?}")
    };
    let forces = u
        .entities
        .iter()
        .find(|e| e.id == "truth/contact_forces")
        .unwrap();
    assert_eq!(forces.arrows.len(), 1);
    let a = &forces.arrows[0];
    let q = a.pose.unwrap().orientation.unwrap();
    let dir = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z))
        * Vector3::x();
    assert_relative_eq!(dir, Vector3::z(), epsilon = 1e-9);
    assert_relative_eq!(a.shaft_length + a.head_length, 40.0 * ARROW_M_PER_N);
    // The kinematic plant has no forces: no arrows.
    truth.plant = Backend::Kinematic as u8;
    out.clear();
    scene.take_truth(&truth, &mut out);
    let Some(Out::Truth(u)) = out.first() else {
        panic!()
    };
    assert!(u.entities.iter().all(|e| e.arrows.is_empty()));
}

#[test]
fn every_message_encodes_to_its_schema_and_decodes_back() {
    use prost::Message as _;
    let (plan, targets, curve, d) = in_the_bend();
    let mut scene = Scene::new(
        RobotParams::default(),
        &PhysicsConfig::default(),
        Some(d),
        Route::paper_case1().fittings,
    );
    scene.take_plan(&plan);
    scene.take_curve(&curve);
    let mut out = vec![];
    scene.take_targets(&targets, &mut out);
    assert_eq!(out.len(), 3, "pipe, frames, robot: {out:?}");
    for o in &out {
        let schema = schema_of(o.topic()).unwrap();
        assert_eq!(schema.encoding, "protobuf");
        let mut buf = vec![];
        o.encode(&mut buf).unwrap();
        match o {
            Out::Frames(f) => {
                assert_eq!(schema.name, "foxglove.FrameTransforms");
                assert_eq!(&FrameTransforms::decode(&buf[..]).unwrap(), f);
            }
            Out::Robot(u) | Out::Pipe(u) | Out::Truth(u) => {
                assert_eq!(schema.name, "foxglove.SceneUpdate");
                assert_eq!(&SceneUpdate::decode(&buf[..]).unwrap(), u);
            }
        }
    }
}

#[test]
fn the_urdf_has_every_link_and_joint_where_the_scene_has_them() {
    let robot = RobotParams::default();
    let g = Geometry::of(&robot, &PhysicsConfig::default());
    let text = urdf::urdf("pipesnake", &robot, &g);
    let n = robot.units();
    let count = |tag: &str| text.matches(tag).count();
    assert_eq!(
        count("<link name="),
        2 * n + 2 * n,
        "2n links and two wheels per axle"
    );
    assert_eq!(count("type=\"revolute\""), 2 * n - 1);
    assert_eq!(count("type=\"continuous\""), 2 * n);
    assert!(text.contains("<joint name=\"yaw1\" type=\"revolute\">"));
    assert!(text.contains(&format!(
        "<limit lower=\"{}\" upper=\"{}\" effort=\"7.3\"",
        -robot.yaw_limit_rad, robot.yaw_limit_rad
    )));
    // Joint origins at (−l, 0, 0), like the scene's transforms.
    assert!(text.contains(&format!(
        "<origin xyz=\"{} 0 0\" rpy=\"0 0 0\"/><axis xyz=\"0 0 1\"/>",
        -robot.link_length_m
    )));
    // The masses add to the robot's.
    let mass: f64 = text
        .split("<mass value=\"")
        .skip(1)
        .map(|s| s[..s.find('"').unwrap()].parse::<f64>().unwrap())
        .sum();
    assert_relative_eq!(mass, robot.mass_kg, epsilon = 1e-4);
    // Every opened element is closed: the file parses as XML.
    assert_eq!(count("<link "), count("</link>"));
    assert_eq!(count("<joint "), count("</joint>"));
}

/// docs/foxglove-layout.json refers to what a log has: its 3-D panel to the scene's topics and
/// a frame the scene writes, its plots to numeric fields of the stack's messages (Foxglove's
/// message paths: `topic.field[index].field`).
#[test]
fn the_shipped_foxglove_layout_refers_to_fields_that_exist() {
    use pipesnake_types::messages::{Health, OperatorCommand};
    let layout: serde_json::Value =
        serde_json::from_str(include_str!("../../../docs/foxglove-layout.json")).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let three_d = &panels["3D!pipesnake"];
    for topic in three_d["topics"].as_object().unwrap().keys() {
        assert!(TOPICS.iter().any(|(t, _)| t == topic), "{topic}");
    }
    let follow = three_d["followTf"].as_str().unwrap();
    let n = RobotParams::default().units();
    assert!(
        (1..=2 * n).any(|k| link_frame(Tree::Present, k) == follow),
        "{follow}"
    );
    let example = |topic: &str| -> serde_json::Value {
        match topic {
            "plan" => serde_json::to_value(Plan::default()),
            "joint_targets" => serde_json::to_value(JointTargets::default()),
            "servo_state" => serde_json::to_value(ServoState::default()),
            "ground_truth" => serde_json::to_value(GroundTruth::default()),
            "operator" => serde_json::to_value(OperatorCommand::default()),
            "health" => serde_json::to_value(Health::default()),
            t => panic!("the layout plots topic {t}, which the stack does not have"),
        }
        .unwrap()
    };
    let mut paths = 0;
    for (id, panel) in panels {
        // The panels a layout's tiles name exist.
        assert!(layout.to_string().contains(&format!("\"{id}\"")));
        for p in panel["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            let (topic, rest) = path.split_once('.').unwrap();
            let mut v = example(topic);
            for part in rest.split('.') {
                let (name, index) = match part.split_once('[') {
                    Some((name, i)) => (
                        name,
                        Some(i.trim_end_matches(']').parse::<usize>().unwrap()),
                    ),
                    None => (part, None),
                };
                v = v
                    .get(name)
                    .unwrap_or_else(|| panic!("{path}: no field {name}"))
                    .clone();
                if let Some(i) = index {
                    v = v
                        .get(i)
                        .unwrap_or_else(|| panic!("{path}: no element {i}"))
                        .clone();
                }
            }
            assert!(v.is_number(), "{path} is not a number: {v}");
            paths += 1;
        }
    }
    assert!(paths >= 10, "{paths}");
}
