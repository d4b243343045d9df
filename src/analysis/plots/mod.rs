//! The figures of a run, as PNG and SVG via `plotters`.
//!
//! * `<stem>_joints`: q and q_d per joint vs time;
//! * `<stem>_tracking_error`: joint errors vs time, and the Cartesian
//!   position (and orientation) error norm for Cartesian runs;
//! * `<stem>_ee_path`: the end-effector path against the reference in the
//!   plane of the motion (the circle figure);
//! * `<stem>_effort`: τ vs time per joint with the effort limits;
//! * `<stem>_lateness`: wake-up lateness vs time;
//! * `<stem>_contact`: the normal contact force (and, for force laws, the
//!   force along the reference against the reference) and the penetration
//!   vs time;
//! * `<stem>_latency_percentiles`: the latency distributions as
//!   HdrHistogram percentile plots (log x-axis of 1/(1−p));
//! * adaptive runs: `<stem>_parameter_estimates`, each adapted parameter's
//!   estimate vs time against its true value (at most
//!   [`MAX_ESTIMATE_PANELS`]), and `<stem>_lyapunov`, the Lyapunov function
//!   `V` and its two parts vs time.
//!
//! Text is drawn with the DejaVu Sans font compiled into the binary
//! (registered with plotters' `ab_glyph` backend), so the PNGs look the same
//! on every machine whatever fonts it has. SVGs name the `sans-serif`
//! family (the viewer's font). Long signals are drawn from the decimated
//! [`super::series::Series`]: means for q, q_d, τ; min/max envelopes for
//! errors and lateness, so no spike disappears.
//!
//! One file per part: [`figure`] (the [`Figure`](figure) machinery),
//! [`style`] (axes, legends, styles), one file per family of figures
//! ([`motion`], [`contact`], [`timing`], [`estimates`]) and [`write`]
//! ([`write_all`]).

pub mod contact;
pub mod estimates;
pub mod figure;
pub mod motion;
pub mod style;
pub mod timing;
pub mod write;

pub use estimates::MAX_ESTIMATE_PANELS;
pub use figure::{PlotError, PlotFile, register_font};
pub use write::write_all;
