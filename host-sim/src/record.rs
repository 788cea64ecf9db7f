//! What a closed-loop run records: one [`StepRecord`] per NMPC tick (60 Hz) and the scenario facts the plots
//! need. Written as JSON lines (`steps.jsonl`, one header line then one line per tick) and read back by the
//! plots, so a log can be re-plotted without re-running.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufWriter, Write};
use std::path::Path;
use tandem_core::control::payload::PayloadEstimate;
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{BODIES, NLAMBDA, ROBOTS};

/// The first line of a run log: what the plots draw besides the time series.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunHeader {
    pub scenario: String,
    /// NMPC sample time (s).
    pub ts: f64,
    /// Safety distance of the barrier functions (m).
    pub d_thr: f64,
    pub obstacles: Vec<ObstacleInfo>,
    /// Payload start and goal in the plane (m).
    pub start_xy: [f64; 2],
    pub goal_xy: [f64; 2],
    /// Push windows, for shading the time plots.
    pub pushes: Vec<PushWindow>,
    /// With `[controller] estimate_payload`: the plant's true payload, to draw the estimate against.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_truth: Option<PayloadTruth>,
}

/// The true payload, as the estimator's parameters: its mass and its centre of mass along the bar from
/// where the controller's model puts it.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct PayloadTruth {
    pub mass_kg: f64,
    pub com_offset_m: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ObstacleInfo {
    pub xy: [f64; 2],
    /// Physical radius (m), drawn solid; the safe set's boundary is the circle of radius `d_thr`.
    pub radius: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PushWindow {
    pub t0: f64,
    pub t1: f64,
    /// One of [`BODY_NAMES`](tandem_mission::scenario::BODY_NAMES).
    pub body: String,
    /// World-frame force (N).
    pub force: [f64; 3],
}

/// One NMPC tick. Per-body arrays are in [`BODY_NAMES`](tandem_mission::scenario::BODY_NAMES) order; legs in FR, FL, RR, RL order.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StepRecord {
    /// Time of the tick (s).
    pub t: f64,
    /// True plant state at the tick: per body `[p(3), θ(3), ṗ(3), ω(3)]` (FORMULATION.md order).
    pub x: [[f64; NX_SRB]; BODIES],
    /// The state handed to the NMPC (noise, reconstructed payload).
    pub x_meas: [[f64; NX_SRB]; BODIES],
    /// The reference of stage 0 for each body.
    pub x_ref: [[f64; NX_SRB]; BODIES],
    /// Planned CoM positions of each body over the horizon (stages 0..N), for drawing the plan.
    pub plan_p: Vec<[[f64; 3]; BODIES]>,
    /// The GRFs applied over this tick (after clipping to the friction cone), per robot and leg (N).
    pub grf: [[[f64; 3]; 4]; ROBOTS],
    /// Stance flags per robot and leg over this tick.
    pub contact: [[bool; 4]; ROBOTS],
    /// The NMPC's first interaction wrench per robot, `(fx, fy, fz, τx, τy)`.
    pub lambda: [[f64; NLAMBDA]; ROBOTS],
    /// The plant's own mount constraint wrench per robot, averaged over the tick, same layout.
    pub lambda_plant: [[f64; NLAMBDA]; ROBOTS],
    /// `h` of every body against every obstacle at the tick (true state): `h[obstacle][body]` (m).
    pub h: Vec<[f64; BODIES]>,
    /// Wall time of the NMPC solve (ms).
    pub solve_ms: f64,
    pub iterations: usize,
    /// The solver status (`converged`, `relaxed`, `max_iterations`, …).
    pub status: String,
    /// Barrier rows the plan relaxed.
    pub relaxed_rows: usize,
    /// Largest mount-point mismatch in the plant over this tick, before its drift projection (m).
    pub mount_error: f64,
    /// Full-order plants: trunk (base) height of each robot at the end of the tick (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trunk_z: Option<[f64; ROBOTS]>,
    /// Full-order plants: the largest |torque| applied to each joint over the tick, per robot (N m; clipped
    /// to the limits).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_max: Option<[[f64; 12]; ROBOTS]>,
    /// Full-order plants: the largest |torque| the controller demanded of each joint over the tick's WBC
    /// steps, at the states they measured and before any clip, per robot (N m;
    /// [`crate::run::FullOrder::tau_demand`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_demand: Option<[[f64; 12]; ROBOTS]>,
    /// Full-order plants: the smallest margin of any joint to its range over the tick, per robot (rad; the
    /// Go2 runtime faults below its `joint_margin_rad`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_margin: Option<[f64; ROBOTS]>,
    /// With `[controller] estimate_payload`: the payload estimate the NMPC worked with this tick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_estimate: Option<PayloadEstimate>,
}

/// Writes a log: the header on the first line, then one record per line.
pub fn write_log(path: &Path, header: &RunHeader, steps: &[StepRecord]) -> Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(file);
    serde_json::to_writer(&mut w, header)?;
    writeln!(w)?;
    for s in steps {
        serde_json::to_writer(&mut w, s)?;
        writeln!(w)?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

/// Reads a log written by [`write_log`]; errors name the line.
pub fn read_log(path: &Path) -> Result<(RunHeader, Vec<StepRecord>)> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let first = lines
        .next()
        .with_context(|| format!("{}: empty log", path.display()))??;
    let header: RunHeader =
        serde_json::from_str(&first).with_context(|| format!("{}: line 1 (the header)", path.display()))?;
    let mut steps = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line?;
        let step =
            serde_json::from_str(&line).with_context(|| format!("{}: line {}", path.display(), i + 2))?;
        steps.push(step);
    }
    Ok((header, steps))
}
