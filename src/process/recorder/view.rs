//! The recorder's hooks for the live view's panels: the topics of
//! `log::tracking` (tracking error, Cartesian error, effort limits) and
//! `log::markers` (`/scene/markers`), fed from each state and command.

use super::error::RecordError;
use crate::config::Experiment;
use crate::ipc::telemetry::{ControllerRecord, PlantRecord};
use crate::log::writer::{LogError, McapLog};
use crate::model::Model;

/// The topics for the live view's panels (`log::tracking`,
/// `log::markers`), registered on `log` for `exp`.
pub(super) fn topics<W: std::io::Write + std::io::Seek>(
    exp: &Experiment,
    model: &Model,
    log: &mut McapLog<W>,
) -> Result<
    (
        crate::log::tracking::TrackingLog,
        crate::log::markers::SceneMarkers,
    ),
    LogError,
> {
    let cartesian = matches!(
        exp.trajectory,
        crate::config::TrajectorySection::Cartesian(_)
    );
    let names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
    let limits: Vec<f64> = model.joints.iter().map(|j| j.limits.effort).collect();
    let (rate, period) = (exp.rate_hz, exp.period_ns);
    let tracking =
        crate::log::tracking::TrackingLog::create(log, &names, &limits, rate, period, cartesian)?;
    let planes: Vec<crate::log::markers::PlaneShape> = exp
        .environment
        .planes
        .iter()
        .map(|p| crate::log::markers::PlaneShape {
            point: p.point.into(),
            normal: p.normal.into(),
        })
        .collect();
    let markers = crate::log::markers::SceneMarkers::create(log, rate, period, cartesian, &planes)?;
    Ok((tracking, markers))
}

/// The live view's panels as the recorder feeds them: `log::tracking`
/// and `log::markers`.
pub(super) struct ViewTopics {
    /// Tracking error, Cartesian error, effort limits (`log::tracking`).
    pub(super) tracking: crate::log::tracking::TrackingLog,
    /// `/scene/markers` (`log::markers`).
    pub(super) markers: crate::log::markers::SceneMarkers,
}

impl ViewTopics {
    /// The topics of `exp`, registered on `log` (see [`topics`]).
    pub(super) fn create<W: std::io::Write + std::io::Seek>(
        exp: &Experiment,
        model: &Model,
        log: &mut McapLog<W>,
    ) -> Result<Self, LogError> {
        let (tracking, markers) = topics(exp, model, log)?;
        Ok(Self { tracking, markers })
    }

    /// A state for `log::tracking` and `log::markers` (`ee`: the FK
    /// position of its q).
    pub(super) fn state<W: std::io::Write + std::io::Seek>(
        &mut self,
        log: &mut McapLog<W>,
        rec: &PlantRecord,
        ee: Option<[f64; 3]>,
    ) -> Result<(), RecordError> {
        let s = &rec.state;
        let (seq, last, t) = (s.seq, s.is_final(), s.t_pub_ns);
        self.tracking.state(log, seq, last, s.q(), s.qd(), ee, t)?;
        if let Some(p) = ee {
            self.markers
                .state(seq, last, p, rec.contact.active, t, log)?;
        }
        Ok(())
    }

    /// A command for `log::tracking` and `log::markers`.
    pub(super) fn command<W: std::io::Write + std::io::Seek>(
        &mut self,
        log: &mut McapLog<W>,
        rec: &ControllerRecord,
    ) -> Result<(), RecordError> {
        self.tracking.command(log, &rec.cmd)?;
        if let Some((x, _)) = rec.cmd.cartesian() {
            self.markers.target(x);
        }
        Ok(())
    }
}
