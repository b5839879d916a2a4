//! The reference of every topic and field (`docs/topics.md`), generated from the same JSON
//! Schemas the logger writes into each MCAP file — which come from the message types' doc
//! comments — so the documentation cannot drift from the layout: a test compares the committed
//! file with this output (`PIPESNAKE_UPDATE_DOCS=1 cargo test -p pipesnake-types docs` rewrites it).

use crate::messages::*;
use crate::names::Topic;
pub use schemars::JsonSchema;
use serde_json::Value;
use std::fmt::Write;

/// The JSON Schema of `T` as a value.
pub fn schema<T: JsonSchema>() -> Value {
    serde_json::to_value(schemars::schema_for!(T)).unwrap_or_default()
}

/// The JSON Schema of `T` with every local `$ref` (`#/$defs/Header`) replaced by the definition it
/// names and `$defs` dropped: the schema a log's channel carries. Lichtblick's (and older
/// Foxglove's) JSON Schema reader takes a field's `type` and follows no reference, so a channel
/// whose schema refers to `Header` could not be read at all there (seen: "Received message on
/// channel without prior channel info" for every such channel).
pub fn inline_schema<T: JsonSchema>() -> Value {
    let mut s = schema::<T>();
    let defs = s
        .as_object_mut()
        .and_then(|o| o.remove("$defs"))
        .unwrap_or(Value::Null);
    fn resolve(v: &mut Value, defs: &Value, depth: usize) {
        match v {
            Value::Object(o) => {
                let target = o
                    .get("$ref")
                    .and_then(|r| r.as_str())
                    .and_then(|r| r.strip_prefix("#/$defs/"))
                    .and_then(|name| defs.get(name))
                    .cloned();
                if let (Some(mut def), true) = (target, depth < 16) {
                    o.remove("$ref");
                    resolve(&mut def, defs, depth + 1);
                    if let Value::Object(d) = def {
                        for (k, val) in d {
                            // The field's own description stays.
                            o.entry(k).or_insert(val);
                        }
                    }
                }
                for val in o.values_mut() {
                    resolve(val, defs, depth);
                }
            }
            Value::Array(a) => a.iter_mut().for_each(|val| resolve(val, defs, depth)),
            _ => {}
        }
    }
    resolve(&mut s, &defs, 0);
    s
}

/// Every topic with its message type name (as iceoryx2 and the MCAP schema name it), its size
/// and its schema.
pub fn topics() -> Vec<(Topic, &'static str, usize, Value)> {
    fn one<T: JsonSchema + iceoryx2::prelude::ZeroCopySend>(
        t: Topic,
    ) -> (Topic, &'static str, usize, Value) {
        // SAFETY: type_name only returns the static string the derive generated.
        let name = unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() };
        (t, name, std::mem::size_of::<T>(), schema::<T>())
    }
    vec![
        one::<OperatorCommand>(Topic::Operator),
        one::<Plan>(Topic::Plan),
        one::<TargetCurve>(Topic::Curve),
        one::<JointTargets>(Topic::JointTargets),
        one::<ServoState>(Topic::ServoState),
        one::<GroundTruth>(Topic::GroundTruth),
        one::<Health>(Topic::Health),
        one::<RouteChoice>(Topic::RouteChoice),
        one::<RouteStatus>(Topic::RouteStatus),
    ]
}

fn type_of(v: &Value) -> String {
    if let Some(r) = v["$ref"].as_str() {
        let name = r.rsplit('/').next().unwrap_or(r);
        return format!("[`{name}`](#{})", name.to_lowercase());
    }
    match v["type"].as_str() {
        Some("array") => {
            let n = v["maxItems"]
                .as_u64()
                .map(|n| format!("; {n}"))
                .unwrap_or_default();
            format!("[{}{n}]", type_of(&v["items"]))
        }
        Some("integer") => v["format"]
            .as_str()
            .unwrap_or("integer")
            .replace("uint", "u")
            .replace("int", "i"),
        Some("number") => "f64".into(),
        Some(t) => t.into(),
        None => "?".into(),
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace('|', "\\|")
}

fn fields(out: &mut String, v: &Value) {
    out.push_str("| field | type | meaning (units in the name and here) |\n|---|---|---|\n");
    if let Some(props) = v["properties"].as_object() {
        for (name, p) in props {
            let _ = writeln!(
                out,
                "| `{name}` | {} | {} |",
                type_of(p),
                one_line(p["description"].as_str().unwrap_or(""))
            );
        }
    }
    out.push('\n');
}

/// `docs/topics.md`.
pub fn topics_markdown() -> String {
    let mut out = String::from(
        "# Topics and fields\n\n\
         Generated from the message types (`shared-types/src/messages.rs`) by\n\
         `PIPESNAKE_UPDATE_DOCS=1 cargo test -p pipesnake-types docs`; a test fails when this file\n\
         is out of date. Every topic is one iceoryx2 publish-subscribe service `<prefix>/<topic>`\n\
         with an event service of the same name, a `#[repr(C)]` payload of fixed size, and one\n\
         MCAP channel of the same name in a log (JSON messages, this schema as `jsonschema`).\n\
         Units are SI and in the names; times are CLOCK_MONOTONIC ns; frames and sign conventions\n\
         are those written at the top of `crates/control/src/lib.rs`.\n\n",
    );
    let mut defs = serde_json::Map::new();
    for (topic, name, size, s) in topics() {
        let _ = writeln!(
            out,
            "## `{}`: {name}\n\n{}\n\n{size} bytes.\n",
            topic.leaf(),
            one_line(s["description"].as_str().unwrap_or(""))
        );
        fields(&mut out, &s);
        if let Some(d) = s["$defs"].as_object() {
            defs.extend(d.clone());
        }
    }
    for (name, d) in defs {
        let _ = writeln!(
            out,
            "## {name}\n\n{}\n",
            one_line(d["description"].as_str().unwrap_or(""))
        );
        fields(&mut out, &d);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_channels_schema_refers_to_nothing_and_keeps_every_field() {
        use crate::messages::{Plan, ServoState};
        fn refs(v: &serde_json::Value) -> usize {
            match v {
                serde_json::Value::Object(o) => {
                    o.contains_key("$ref") as usize + o.values().map(refs).sum::<usize>()
                }
                serde_json::Value::Array(a) => a.iter().map(refs).sum(),
                _ => 0,
            }
        }
        let full = super::schema::<ServoState>();
        assert!(refs(&full) > 0, "schemars refers to its definitions");
        let s = super::inline_schema::<ServoState>();
        assert_eq!(refs(&s), 0, "{s}");
        assert!(s.get("$defs").is_none());
        // Header and ServoReading are inline, typed, with their fields and the field's own doc.
        assert_eq!(s["properties"]["header"]["type"], "object");
        assert!(s["properties"]["header"]["properties"]["stamp_ns"].is_object());
        assert_eq!(
            s["properties"]["header"]["description"],
            full["properties"]["header"]["description"]
        );
        assert_eq!(s["properties"]["yaw"]["items"]["type"], "object");
        assert!(s["properties"]["yaw"]["items"]["properties"]["position_rad"].is_object());
        let p = super::inline_schema::<Plan>();
        assert_eq!(
            p["properties"].as_object().unwrap().len(),
            super::schema::<Plan>()["properties"]
                .as_object()
                .unwrap()
                .len()
        );
    }

    #[test]
    fn docs_topics_md_is_up_to_date() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/topics.md");
        let generated = super::topics_markdown();
        if std::env::var_os("PIPESNAKE_UPDATE_DOCS").is_some() {
            std::fs::write(&path, &generated).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == generated,
            "docs/topics.md is out of date: PIPESNAKE_UPDATE_DOCS=1 cargo test -p pipesnake-types docs"
        );
        // Every field of every topic is documented.
        for (topic, _, _, s) in super::topics() {
            for (field, p) in s["properties"].as_object().unwrap() {
                let has = p["description"].as_str().is_some_and(|d| !d.is_empty());
                assert!(has, "{}.{field} has no doc comment", topic.leaf());
            }
        }
    }
}
