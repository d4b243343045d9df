//! Keeps docs/PROTOCOL.md true: every layout table there (a
//! `<!-- layout TYPE TYPE_NAME -->` marker, a `Size N bytes, alignment A.`
//! line and a table `| field | type | offset | size | … |`) must list the
//! fields of the Rust type in order with their exact type, offset and size,
//! and the iceoryx2 type name, size and alignment must be the type's own.
//! A failure names the row to change (or add, or remove) and gives its new
//! text.

use core::mem::{align_of, offset_of, size_of};
use std::any::type_name_of_val;

use iceoryx2::prelude::ZeroCopySend;

use super::messages::{CommandMsg, StateMsg};
use super::ports::slot::{CommandSlot, Generation, StateSlot};

/// One field of a Rust type as the document must show it.
#[derive(Debug, Clone, PartialEq)]
struct Field {
    name: &'static str,
    ty: String,
    offset: usize,
    size: usize,
}

/// A type's layout: its fields (in declaration order), size, alignment
/// and iceoryx2 type name.
struct Layout {
    rust: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

/// The short Rust name of a field's type as the document writes it:
/// `u64`, `[f64; 12]`, `StateMsg`.
fn short(ty: &str) -> String {
    // `torqueloop::ipc::messages::StateMsg` -> `StateMsg`
    if ty.starts_with('[') {
        return ty.to_string();
    }
    ty.rsplit("::").next().unwrap_or(ty).to_string()
}

/// The layout of `$t` (a value `$v` of it) with the listed fields. The
/// fields must be *all* the type's fields: `check_complete` proves it
/// (they must tile the type without gaps).
macro_rules! layout {
    ($t:ty, $v:expr, [$($f:ident),* $(,)?]) => {{
        let v: $t = $v;
        Layout {
            rust: stringify!($t),
            // SAFETY: type_name is only unsafe to implement, not to call.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f),
                ty: short(type_name_of_val(&v.$f)),
                offset: offset_of!($t, $f),
                size: size_of_val(&v.$f),
            }),*],
        }
    }};
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(Generation, Generation::default(), [epoch, count]),
        layout!(
            StateSlot,
            StateSlot {
                generation: Generation::default(),
                msg: StateMsg::zeroed()
            },
            [generation, msg]
        ),
        layout!(
            StateMsg,
            StateMsg::zeroed(),
            [
                seq,
                t_plant,
                t_pub_ns,
                dof,
                flags,
                q,
                qd,
                tau_applied,
                period_ns,
                experiment_hash,
                model_fingerprint,
                protocol_version,
                reserved,
                wrench,
            ]
        ),
        layout!(
            CommandSlot,
            CommandSlot {
                generation: Generation::default(),
                msg: CommandMsg::zeroed()
            },
            [generation, msg]
        ),
        layout!(
            CommandMsg,
            CommandMsg::zeroed(),
            [
                answers_seq,
                t_state_received_ns,
                t_sent_ns,
                dof,
                flags,
                tau,
                q_d,
                qd_d,
                x_d,
                quat_d,
                has_cartesian,
                protocol_version,
            ]
        ),
    ]
}

/// The listed fields tile the type from 0 to its size: a field added to
/// the Rust type but not to [`layouts`] leaves a gap (or a tail) and fails
/// here, so the document check below can never skip a field.
fn check_complete(l: &Layout) -> Vec<String> {
    let mut errors = Vec::new();
    let mut end = 0;
    for f in &l.fields {
        if f.offset != end {
            errors.push(format!(
                "{}: {} bytes at offset {end} before `{}` belong to no listed field: \
                 add the new field to layouts() in src/ipc/protocol_doc.rs (and a row to docs/PROTOCOL.md)",
                l.rust,
                f.offset.saturating_sub(end),
                f.name
            ));
        }
        end = f.offset + f.size;
    }
    if end != l.size {
        errors.push(format!(
            "{}: bytes {end}..{} after `{}` belong to no listed field: add the new field(s) to \
             layouts() in src/ipc/protocol_doc.rs (and the row(s) to docs/PROTOCOL.md)",
            l.rust,
            l.size,
            l.fields.last().map_or("", |f| f.name)
        ));
    }
    errors
}

/// A layout table of the document.
#[derive(Debug)]
struct DocTable {
    /// Line number (1-based) of the marker.
    line: usize,
    type_name: String,
    size_line: Option<(usize, String)>,
    /// (line number, cells) of each data row.
    rows: Vec<(usize, Vec<String>)>,
}

/// The `<!-- layout RUST TYPE_NAME -->` tables of `doc`, by Rust name.
fn doc_tables(doc: &str) -> Vec<(String, DocTable)> {
    let lines: Vec<&str> = doc.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if let Some(rest) = l
            .strip_prefix("<!-- layout ")
            .and_then(|r| r.strip_suffix("-->"))
        {
            let mut parts = rest.split_whitespace();
            let rust = parts.next().unwrap_or("").to_string();
            let type_name = parts.next().unwrap_or("").to_string();
            let mut t = DocTable {
                line: i + 1,
                type_name,
                size_line: None,
                rows: Vec::new(),
            };
            let mut j = i + 1;
            // Up to the table: the size line.
            while j < lines.len() && !lines[j].trim_start().starts_with('|') {
                if lines[j].trim_start().starts_with("Size ") {
                    t.size_line = Some((j + 1, lines[j].trim().to_string()));
                }
                j += 1;
            }
            // The table: header, separator, rows.
            let mut k = 0;
            while j < lines.len() && lines[j].trim_start().starts_with('|') {
                if k >= 2 {
                    let cells = lines[j]
                        .trim()
                        .trim_matches('|')
                        .split('|')
                        .map(|c| c.trim().to_string())
                        .collect();
                    t.rows.push((j + 1, cells));
                }
                k += 1;
                j += 1;
            }
            out.push((rust, t));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// The row the document must have for `f` (its first four cells).
fn row_text(f: &Field) -> String {
    format!("| {} | {} | {} | {} |", f.name, f.ty, f.offset, f.size)
}

/// Every difference between the document and the Rust layouts, each
/// naming the line to change and the text it must have.
fn check_doc(doc: &str, path: &str) -> Vec<String> {
    let tables = doc_tables(doc);
    let mut errors = Vec::new();
    for l in layouts() {
        errors.extend(check_complete(&l));
        let Some((_, t)) = tables.iter().find(|(r, _)| *r == l.rust) else {
            errors.push(format!(
                "{path}: no table for {} (add `<!-- layout {} {} -->`, `Size {} bytes, alignment {}.` and its table)",
                l.rust, l.rust, l.type_name, l.size, l.align
            ));
            continue;
        };
        if t.type_name != l.type_name {
            errors.push(format!(
                "{path}:{}: {} has the iceoryx2 type name `{}`, the marker says `{}`",
                t.line, l.rust, l.type_name, t.type_name
            ));
        }
        let want_size = format!("Size {} bytes, alignment {}.", l.size, l.align);
        match &t.size_line {
            Some((_, s)) if *s == want_size => {}
            Some((n, s)) => errors.push(format!(
                "{path}:{n}: {}: change `{s}` to `{want_size}`",
                l.rust
            )),
            None => errors.push(format!(
                "{path}:{}: {}: add the line `{want_size}` after the marker",
                t.line, l.rust
            )),
        }
        for (i, f) in l.fields.iter().enumerate() {
            let want = [
                f.name.to_string(),
                f.ty.clone(),
                f.offset.to_string(),
                f.size.to_string(),
            ];
            match t.rows.get(i) {
                Some((n, cells)) if cells.len() >= 4 && cells[..4] == want => {}
                Some((n, cells)) => errors.push(format!(
                    "{path}:{n}: {} row {} is `| {} |`: change its first four cells to `{}` \
                     (units and meaning are not checked)",
                    l.rust,
                    i + 1,
                    cells
                        .iter()
                        .take(4)
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(" | "),
                    row_text(f)
                )),
                None => {
                    let after = t.rows.last().map_or(t.line, |(n, _)| *n);
                    errors.push(format!(
                        "{path}:{after}: {} has no row for `{}`: add after line {after} \
                         `{} <unit> | <meaning> |`",
                        l.rust,
                        f.name,
                        row_text(f)
                    ));
                }
            }
        }
        for (n, cells) in t.rows.iter().skip(l.fields.len()) {
            errors.push(format!(
                "{path}:{n}: {} has no field `{}` after `{}`: remove the row",
                l.rust,
                cells.first().map_or("", String::as_str),
                l.fields.last().map_or("", |f| f.name)
            ));
        }
    }
    errors
}

#[test]
fn protocol_doc_layout_tables_match_the_rust_types() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/PROTOCOL.md");
    let doc = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let errors = check_doc(&doc, "docs/PROTOCOL.md");
    assert!(
        errors.is_empty(),
        "docs/PROTOCOL.md differs from the Rust layouts:\n  {}",
        errors.join("\n  ")
    );
}

#[test]
fn the_protocol_doc_check_names_the_row_to_change() {
    // A document that is wrong in each way the check knows.
    let doc = "\
<!-- layout Generation torqueloop::Generation -->
Size 16 bytes, alignment 4.

| field | type | offset | size | unit | meaning |
|---|---|---|---|---|---|
| epoch | u64 | 0 | 16 | ns | x |
| count | u64 | 8 | 8 | — | x |
| extra | u32 | 16 | 4 | — | x |

<!-- layout StateSlot torqueloop::Wrong -->
Size 368 bytes, alignment 8.

| field | type | offset | size | unit | meaning |
|---|---|---|---|---|---|
| generation | Generation | 0 | 16 | — | x |
";
    let e = check_doc(doc, "P.md");
    let has = |s: &str| e.iter().any(|x| x.contains(s));
    assert!(
        has(
            "P.md:2: Generation: change `Size 16 bytes, alignment 4.` to `Size 16 bytes, alignment 8.`"
        ),
        "{e:#?}"
    );
    assert!(
        has(
            "P.md:6: Generation row 1 is `| epoch | u64 | 0 | 16 |`: change its first four cells to `| epoch | u64 | 0 | 8 |`"
        ),
        "{e:#?}"
    );
    assert!(
        has("P.md:8: Generation has no field `extra` after `count`: remove the row"),
        "{e:#?}"
    );
    assert!(
        has(
            "P.md:10: StateSlot has the iceoryx2 type name `torqueloop::StateSlot`, the marker says `torqueloop::Wrong`"
        ),
        "{e:#?}"
    );
    assert!(
        has(&format!(
            "P.md:15: StateSlot has no row for `msg`: add after line 15 `| msg | StateMsg | 16 | {} | <unit> | <meaning> |`",
            size_of::<StateMsg>()
        )),
        "{e:#?}"
    );
    assert!(has("P.md: no table for StateMsg"), "{e:#?}");
    // A field missing from layouts() is found by the tiling check.
    let l = Layout {
        rust: "X",
        type_name: "x",
        size: 24,
        align: 8,
        fields: vec![Field {
            name: "a",
            ty: "u64".into(),
            offset: 0,
            size: 8,
        }],
    };
    assert_eq!(check_complete(&l).len(), 1);
    assert!(check_complete(&l)[0].contains("bytes 8..24 after `a`"));
}
