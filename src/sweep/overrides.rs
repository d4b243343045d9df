//! Setting an axis's value at a dotted key of the experiment's TOML table,
//! the paths of a case's resolved configuration, and the canonical text a
//! case id is the hash of.
//!
//! Key syntax: dotted table keys (`controller.kp`, `plant.payload.mass`);
//! a segment that is a number indexes an array (`environment.plane.0.stiffness`:
//! the first `[[environment.plane]]`). Missing tables on the way are
//! created, so that a key the experiment does not have reaches the
//! experiment's own loader, which refuses it (`deny_unknown_fields`);
//! an array index must exist.

use std::fmt::Write as _;
use std::path::Path;

use sha2::{Digest, Sha256};
use toml::{Table, Value};

/// Version of the case id: a change to [`canonical`] or to what goes into
/// the id bumps it.
pub const CASE_ID_VERSION: &str = "torqueloop-sweep-case-v1";

/// Hex digits of a case id (64 bits of the SHA-256).
pub const CASE_ID_LEN: usize = 16;

/// Sets `value` at the key `segments` of `table`.
pub fn set(table: &mut Table, segments: &[String], value: Value) -> Result<(), String> {
    let mut root = Value::Table(std::mem::take(table));
    let r = set_in(&mut root, segments, 0, value);
    if let Value::Table(t) = root {
        *table = t;
    }
    r
}

fn set_in(here: &mut Value, segs: &[String], depth: usize, value: Value) -> Result<(), String> {
    let seg = &segs[depth];
    let parent = || segs[..depth].join(".");
    let last = depth + 1 == segs.len();
    let slot: &mut Value = match here {
        Value::Table(t) => {
            if last {
                t.insert(seg.clone(), value);
                return Ok(());
            }
            if !t.contains_key(seg.as_str()) && segs[depth + 1].parse::<usize>().is_ok() {
                return Err(format!(
                    "{}: the experiment has no array here to index (write the entry in the base \
                     experiment first)",
                    segs[..=depth].join(".")
                ));
            }
            t.entry(seg.clone())
                .or_insert_with(|| Value::Table(Table::new()))
        }
        Value::Array(a) => {
            let len = a.len();
            let i: usize = seg.parse().map_err(|_| {
                format!(
                    "{} is an array: index its entries by number ({}.0)",
                    parent(),
                    parent()
                )
            })?;
            let Some(item) = a.get_mut(i) else {
                return Err(format!(
                    "{}: index {i} is out of range (the array has {len} entries)",
                    parent()
                ));
            };
            if last {
                *item = value;
                return Ok(());
            }
            item
        }
        other => {
            return Err(format!(
                "{} is a {}, not a table",
                parent(),
                other.type_str()
            ));
        }
    };
    set_in(slot, segs, depth + 1, value)
}

/// The experiment keys that name files relative to the experiment file's
/// directory.
pub const PATH_KEYS: &[&[&str]] = &[
    &["experiment", "robot"],
    &["controller_model", "payload_file"],
];

/// Makes the relative file paths of an experiment table absolute against
/// `base_dir` (the base experiment's directory, itself absolute), so that
/// the resolved configuration works from any directory.
pub fn absolutize_paths(table: &mut Table, base_dir: &Path) {
    for keys in PATH_KEYS {
        let Some(Value::Table(t)) = table.get_mut(keys[0]) else {
            continue;
        };
        if let Some(Value::String(p)) = t.get_mut(keys[1])
            && Path::new(p.as_str()).is_relative()
        {
            *p = base_dir.join(p.as_str()).display().to_string();
        }
    }
}

/// The canonical text of a TOML value: keys sorted, floats in Rust's
/// shortest round-trip form, strings JSON-quoted; independent of the
/// table's insertion order.
pub fn canonical(v: &Value) -> String {
    let mut out = String::new();
    write_canonical(v, &mut out);
    out
}

fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::String(s) => out.push_str(&serde_json::Value::String(s.clone()).to_string()),
        Value::Integer(i) => {
            let _ = write!(out, "{i}");
        }
        Value::Float(f) => {
            let _ = write!(out, "{f:?}");
        }
        Value::Boolean(b) => {
            let _ = write!(out, "{b}");
        }
        Value::Datetime(d) => {
            let _ = write!(out, "@{d}");
        }
        Value::Array(a) => {
            out.push('[');
            for (k, x) in a.iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                write_canonical(x, out);
            }
            out.push(']');
        }
        Value::Table(t) => {
            let mut keys: Vec<&String> = t.keys().collect();
            keys.sort();
            out.push('{');
            for (k, key) in keys.into_iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                out.push_str(&serde_json::Value::String(key.clone()).to_string());
                out.push(':');
                write_canonical(&t[key], out);
            }
            out.push('}');
        }
    }
}

/// A case's id: the first [`CASE_ID_LEN`] hex digits of the SHA-256 of
/// [`CASE_ID_VERSION`], the canonical resolved configuration (before its
/// paths are made absolute and before its run identity is set, so the id
/// is the same in every checkout) and the case's seed.
pub fn case_id(resolved: &Table, seed: u64) -> String {
    let mut h = Sha256::new();
    h.update(CASE_ID_VERSION.as_bytes());
    h.update(b"\n");
    h.update(canonical(&Value::Table(resolved.clone())).as_bytes());
    h.update(format!("\nseed={seed}\n").as_bytes());
    let digest = h.finalize();
    let mut id = String::with_capacity(CASE_ID_LEN);
    for b in digest.iter().take(CASE_ID_LEN / 2) {
        let _ = write!(id, "{b:02x}");
    }
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segs(k: &str) -> Vec<String> {
        k.split('.').map(str::to_string).collect()
    }

    const BASE: &str = r#"[experiment]
robot = "robots/x.toml"
[controller]
law = "pd"
kp = 1.0
[[environment.plane]]
stiffness = 1.0
[[environment.plane]]
stiffness = 2.0
"#;

    #[test]
    fn keys_are_set_anywhere_and_arrays_are_indexed() {
        let mut t: Table = BASE.parse().unwrap();
        set(&mut t, &segs("controller.kp"), Value::Float(5.0)).unwrap();
        set(&mut t, &segs("controller.law"), Value::String("ct".into())).unwrap();
        set(&mut t, &segs("plant.payload.mass"), Value::Float(2.0)).unwrap();
        set(
            &mut t,
            &segs("environment.plane.1.stiffness"),
            Value::Float(9.0),
        )
        .unwrap();
        assert_eq!(t["controller"]["kp"], Value::Float(5.0));
        assert_eq!(t["controller"]["law"].as_str(), Some("ct"));
        assert_eq!(t["plant"]["payload"]["mass"], Value::Float(2.0));
        assert_eq!(t["environment"]["plane"][1]["stiffness"], Value::Float(9.0));
        assert_eq!(t["environment"]["plane"][0]["stiffness"], Value::Float(1.0));
        let e = set(
            &mut t,
            &segs("environment.plane.2.stiffness"),
            Value::Float(1.0),
        )
        .unwrap_err();
        assert!(
            e.contains("environment.plane: index 2 is out of range (the array has 2"),
            "{e}"
        );
        let e = set(&mut t, &segs("environment.plane.x"), Value::Float(1.0)).unwrap_err();
        assert!(e.contains("is an array: index"), "{e}");
        let e = set(&mut t, &segs("plant.wall.0.x"), Value::Float(1.0)).unwrap_err();
        assert!(
            e.contains("plant.wall: the experiment has no array here"),
            "{e}"
        );
        let e = set(&mut t, &segs("controller.kp.x"), Value::Float(1.0)).unwrap_err();
        assert!(e.contains("controller.kp is a float, not a table"), "{e}");
    }

    #[test]
    fn ids_do_not_depend_on_key_order_and_change_with_any_value() {
        let a: Table = "[x]\na = 1\nb = 2.5\n[y]\nc = \"s\"\n".parse().unwrap();
        let b: Table = "[y]\nc = \"s\"\n[x]\nb = 2.5\na = 1\n".parse().unwrap();
        assert_eq!(
            canonical(&Value::Table(a.clone())),
            r#"{"x":{"a":1,"b":2.5},"y":{"c":"s"}}"#
        );
        assert_eq!(case_id(&a, 1), case_id(&b, 1));
        assert_eq!(case_id(&a, 1).len(), CASE_ID_LEN);
        assert_ne!(case_id(&a, 1), case_id(&a, 2));
        let c: Table = "[x]\na = 1\nb = 2.5000000001\n[y]\nc = \"s\"\n"
            .parse()
            .unwrap();
        assert_ne!(case_id(&a, 1), case_id(&c, 1));
        // an integer and a float of the same value are different configurations
        let d: Table = "[x]\na = 1.0\nb = 2.5\n[y]\nc = \"s\"\n".parse().unwrap();
        assert_ne!(case_id(&a, 1), case_id(&d, 1));
    }

    #[test]
    fn relative_paths_become_absolute() {
        let mut t: Table = BASE.parse().unwrap();
        t.insert("controller_model".into(), Value::Table(Table::new()));
        t["controller_model"]
            .as_table_mut()
            .unwrap()
            .insert("payload_file".into(), Value::String("/abs/p.toml".into()));
        absolutize_paths(&mut t, Path::new("/base/dir"));
        assert_eq!(
            t["experiment"]["robot"].as_str(),
            Some("/base/dir/robots/x.toml")
        );
        assert_eq!(
            t["controller_model"]["payload_file"].as_str(),
            Some("/abs/p.toml")
        );
    }
}
