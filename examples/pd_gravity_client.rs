//! A joint PD + gravity controller of your own, attached to a torqueloop
//! plant through `torqueloop::client`:
//!
//! ```sh
//! torqueloop run configs/planar2r_pd_gravity.toml --external-controller &
//! cargo run --release --example pd_gravity_client -- --config configs/planar2r_pd_gravity.toml
//! ```
//!
//! τ = Kp (q_d − q) − Kd q̇ + g(q), with the gains and the joint goal of the
//! experiment's `[controller]` and `[trajectory.joint] type = "hold"`, and
//! g(q) from the library's RNEA on the experiment's own controller model.
//! Options: `--rate HZ` / `--clock MODE` / `--duration S` as given to the plant, `--spin`
//! (busy-wait for states), `--rt CORE,PRIORITY` (pin + SCHED_FIFO).

use std::process::ExitCode;

use torqueloop::client::{Client, ClientOptions};
use torqueloop::config::{ClockMode, Overrides, TrajectorySection};
use torqueloop::control::ControllerConfig;
use torqueloop::dynamics::{Data, gravity};
use torqueloop::rt::WaitStrategy;
use torqueloop::trajectory::JointTrajectoryConfig;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pd_gravity_client: {e}");
            let mut src = e.source();
            while let Some(s) = src {
                eprintln!("  caused by: {s}");
                src = s.source();
            }
            ExitCode::from(match e.downcast_ref::<torqueloop::client::ClientError>() {
                Some(c) if c.is_refusal() => 2,
                Some(c) if c.is_peer_lost() => 4,
                _ => 1,
            })
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (mut config, mut over, mut spin, mut rt) = (None, Overrides::default(), false, None);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--config" => config = Some(value()?),
            "--rate" => over.rate_hz = Some(value()?.parse()?),
            "--duration" => over.duration = Some(value()?.parse()?),
            "--clock" => {
                over.clock = Some(match value()?.as_str() {
                    "lockstep" => ClockMode::Lockstep,
                    "realtime" => ClockMode::Realtime,
                    c => return Err(format!("--clock {c}: lockstep or realtime").into()),
                })
            }
            "--spin" => spin = true,
            "--rt" => {
                let v = value()?;
                let (c, p) = v.split_once(',').ok_or("--rt CORE,PRIORITY")?;
                rt = Some((c.parse()?, p.parse()?));
            }
            _ => return Err(format!("unknown argument {a} (see the file's doc comment)").into()),
        }
    }
    let config = config.ok_or("--config EXP.toml is required")?;
    let mut opts = ClientOptions::config(&config).overrides(over);
    if spin {
        opts = opts.wait(WaitStrategy::Spin);
    }
    if let Some((core, priority)) = rt {
        opts = opts.realtime(core, priority);
    }
    let mut client = Client::connect(opts)?;
    if let Some(r) = client.realtime() {
        eprintln!("pd_gravity_client: real-time: {}", r.summary());
    }

    // The law's parameters from the experiment file.
    let exp = client
        .experiment()
        .ok_or("attached without the experiment")?;
    let model = exp.controller_model.clone();
    let n = model.dof();
    let ControllerConfig::PdGravity(law) = &exp.controller else {
        return Err(format!("{config}: [controller] law must be \"pd_gravity\"").into());
    };
    let (kp, kd) = law.gains().resolve(n)?;
    let q_d = match &exp.trajectory {
        TrajectorySection::Joint(JointTrajectoryConfig::Hold { q }) => {
            q.clone().unwrap_or_else(|| exp.q0.clone())
        }
        _ => return Err(format!("{config}: needs [trajectory.joint] type = \"hold\"").into()),
    };
    let qd_d = vec![0.0; n];
    let mut data = Data::new(&model);
    let mut tau = vec![0.0; n];

    // The loop: no allocation from here on.
    while let Some(tick) = client.next_tick()? {
        let (q, qd) = (tick.q(), tick.qd());
        gravity(&model, &mut data, q);
        for i in 0..n {
            tau[i] = kp[i] * (q_d[i] - q[i]) - kd[i] * qd[i] + data.g[i];
        }
        tick.answer_with_reference(&tau, &q_d, &qd_d)?;
    }
    let out = client.finish()?;
    println!(
        "pd_gravity_client: {} commands{}",
        out.ticks,
        if out.interrupted { ", interrupted" } else { "" }
    );
    for (name, s) in &out.histograms {
        println!(
            "pd_gravity_client: {name}: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs ({} samples)",
            s.p50_ns as f64 / 1e3,
            s.p99_ns as f64 / 1e3,
            s.max_ns as f64 / 1e3,
            s.count
        );
    }
    Ok(())
}
