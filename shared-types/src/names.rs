//! Service names: one publish-subscribe service per topic, each paired with an event service of
//! the same name that the publisher notifies after every send (iceoryx2 subscribers cannot be
//! waited on directly). Every name lives under one configurable prefix so that parallel runs and
//! tests never see each other; the prefix is also iceoryx2's own `global.prefix`.

/// The topics of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `OperatorCommand`, input → planner.
    Operator,
    /// `Plan`, planner → kinematics, logger.
    Plan,
    /// `TargetCurve`, planner → kinematics, simulator, logger, viewers.
    Curve,
    /// `JointTargets`, kinematics → servo-driver | simulator.
    JointTargets,
    /// `ServoState`, servo-driver | simulator → planner, logger.
    ServoState,
    /// `GroundTruth`, simulator → logger, tests.
    GroundTruth,
    /// `Health`, every process → supervisor, logger.
    Health,
    /// `RouteChoice`, input (the operator's choice of the next fitting) → planner.
    RouteChoice,
    /// `RouteStatus`, planner → input, view, station.
    RouteStatus,
}

impl Topic {
    /// Every topic, in a fixed order.
    pub const ALL: [Topic; 9] = [
        Topic::Operator,
        Topic::Plan,
        Topic::Curve,
        Topic::JointTargets,
        Topic::ServoState,
        Topic::GroundTruth,
        Topic::Health,
        Topic::RouteChoice,
        Topic::RouteStatus,
    ];

    /// The topic's name below the prefix.
    pub fn leaf(self) -> &'static str {
        match self {
            Topic::Operator => "operator",
            Topic::Plan => "plan",
            Topic::Curve => "curve",
            Topic::JointTargets => "joint_targets",
            Topic::ServoState => "servo_state",
            Topic::GroundTruth => "ground_truth",
            Topic::Health => "health",
            Topic::RouteChoice => "route_choice",
            Topic::RouteStatus => "route_status",
        }
    }

    /// The full service name, `<prefix>/<leaf>`.
    pub fn service_name(self, prefix: &str) -> String {
        format!("{prefix}/{}", self.leaf())
    }
}

/// Checks a prefix: 1–32 characters of `[A-Za-z0-9_-]` (it is also a file name prefix).
pub fn validate_prefix(prefix: &str) -> Result<(), String> {
    if prefix.is_empty() || prefix.len() > 32 {
        return Err(format!("prefix {prefix:?} must be 1 to 32 characters long"));
    }
    if !prefix
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "prefix {prefix:?} may only contain A-Z, a-z, 0-9, '_' and '-'"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_prefixed() {
        let names: std::collections::HashSet<_> =
            Topic::ALL.iter().map(|t| t.service_name("ps1")).collect();
        assert_eq!(names.len(), Topic::ALL.len());
        assert!(names.iter().all(|n| n.starts_with("ps1/")));
        assert!(validate_prefix("bad/prefix").is_err());
        assert!(validate_prefix("").is_err());
        assert!(validate_prefix("test-42_a").is_ok());
    }
}
