//! The contact figure: normal force (and the force reference) and
//! penetration.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::figure::*;
use super::style::*;
use crate::analysis::RunAnalysis;

pub(super) struct ContactForces<'a> {
    pub(super) run: &'a RunAnalysis,
    pub(super) caption: &'a str,
}

impl Figure for ContactForces<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 60 + 2 * 340)
    }
    fn title(&self) -> String {
        "Contact force and penetration".into()
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Res {
        let root = framed(root, &self.title(), self.caption)?;
        let c = &self.run.plot.contact;
        let mut lines = Vec::new();
        if let Some(s) = &c.normal_force {
            lines.push((
                "F_n (all planes)".to_string(),
                s,
                ACT_COLOR,
                Style::Envelope,
            ));
        }
        if let Some(s) = &c.force_along_reference {
            lines.push((
                "f along the reference".to_string(),
                s,
                color(2),
                Style::Thin,
            ));
        }
        if let Some(s) = &c.force_reference {
            lines.push(("reference |f_ref|".to_string(), s, REF_COLOR, Style::Dashed));
        }
        let t = union(lines.iter().map(|l| l.1)).0;
        let panels = root.split_evenly((2, 1));
        time_panel(&panels[0], "Contact force", "F [N]", &lines, &[], t)?;
        if let Some(s) = &c.penetration {
            let pen = vec![("max penetration".to_string(), s, color(3), Style::Envelope)];
            time_panel(&panels[1], "Penetration", "δ [m]", &pen, &[], t)?;
        }
        Ok(())
    }
}
