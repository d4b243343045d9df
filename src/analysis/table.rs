//! The tables for people: [`Section`] (rendered as aligned text or as
//! Markdown, so both show the same numbers) and [`num`], the number format
//! of every table and figure.

use std::fmt::Write as _;

/// A titled table: a header row and rows of cells (first column: labels).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Section {
    pub title: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Left-align the value columns too (text values); else right-align
    /// them (numbers).
    pub left_values: bool,
}

impl Section {
    pub(super) fn new(title: impl Into<String>, header: Vec<String>) -> Self {
        Self {
            title: title.into(),
            header,
            rows: Vec::new(),
            left_values: false,
        }
    }

    pub(super) fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }

    /// Aligned plain text: labels left, numbers right.
    pub fn to_text(&self) -> String {
        let cols = self
            .rows
            .iter()
            .chain([&self.header])
            .map(Vec::len)
            .max()
            .unwrap_or(0);
        let mut w = vec![0usize; cols];
        for r in self.rows.iter().chain([&self.header]) {
            for (i, c) in r.iter().enumerate() {
                w[i] = w[i].max(c.chars().count());
            }
        }
        let mut out = String::new();
        let _ = writeln!(out, "{}", self.title);
        let line = |out: &mut String, r: &[String]| {
            out.push_str("  ");
            for (i, c) in r.iter().enumerate() {
                let pad = w[i].saturating_sub(c.chars().count());
                if i == 0 {
                    out.push_str(c);
                    out.push_str(&" ".repeat(pad));
                } else if self.left_values {
                    out.push_str("  ");
                    out.push_str(c);
                    out.push_str(&" ".repeat(pad));
                } else {
                    out.push_str("  ");
                    out.push_str(&" ".repeat(pad));
                    out.push_str(c);
                }
            }
            let trimmed = out.trim_end().len();
            out.truncate(trimmed);
            out.push('\n');
        };
        if self.header.iter().any(|h| !h.is_empty()) {
            line(&mut out, &self.header);
        }
        for r in &self.rows {
            line(&mut out, r);
        }
        out
    }

    /// A GitHub-flavoured Markdown table under a bold title.
    pub fn to_markdown(&self) -> String {
        let cols = self
            .rows
            .iter()
            .chain([&self.header])
            .map(Vec::len)
            .max()
            .unwrap_or(1);
        let cell =
            |r: &[String], i: usize| r.get(i).map_or(String::new(), |c| c.replace('|', "\\|"));
        let mut out = format!("**{}**\n\n|", self.title);
        for i in 0..cols {
            let _ = write!(out, " {} |", cell(&self.header, i));
        }
        out.push_str("\n|");
        for i in 0..cols {
            out.push_str(if i == 0 || self.left_values {
                "---|"
            } else {
                "---:|"
            });
        }
        out.push('\n');
        for r in &self.rows {
            out.push('|');
            for i in 0..cols {
                let _ = write!(out, " {} |", cell(r, i));
            }
            out.push('\n');
        }
        out
    }
}

/// A number for people: 4 significant digits, scientific when tiny/huge.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "—".into()
        } else if v > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        };
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&a) {
        let digits = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.3e}")
    }
}
