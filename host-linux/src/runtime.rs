//! `tandem-go2 run`: the runtime of the paper's offboard computer — per robot a DDS link on its interface
//! and domain and a control loop thread at 500 Hz, the NMPC's thread at 60 Hz, a telemetry writer, and the
//! operator's stops. Start sequence: release each robot's sport mode (`motion_switcher` ReleaseMode,
//! logged), stand up by interpolation, stand under the WBC, then follow the NMPC.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use serde_json::json;
use tandem_core::control::estimator::EstimatorParams;
use tandem_core::control::follow::PlanFollower;
use tandem_core::model::team::{state_offset, LEGS, ROBOTS};
use tandem_core::wbc::Wbc;
use tandem_dds::rpc::{Mode, MotionSwitcherClient};
use tandem_dds::DomainParticipant;
use tandem_mission::setup::{Setup, TS};

use crate::config::{interface_address, Loaded};
use crate::inject::{Fuse, Injection};
use crate::nmpc_loop::{Margin, NmpcLoop};
use crate::pose::PoseInput;
use crate::robot_loop::{Estimate, RobotLoop, Sequence, Shared};
use crate::stop::{Reason, Stop};
use crate::supervisor::{guard, install_panic_hook, remove_panic_hook, Watch, NMPC, THREADS};
use crate::telemetry::{self, EventKind, Summary};

/// How long the loops keep damping after a stop before the runtime exits.
const GRACE: Duration = Duration::from_millis(500);

/// Runs the team until `duration` (s, of wall-clock time from the start) is over or a stop; writes the
/// telemetry into `out`. `inject` is a test's fault ([`crate::inject`]; `None` in every real run).
pub fn run(loaded: &Loaded, out: &Path, duration: Option<f64>, inject: Option<Injection>) -> Result<Summary> {
    let (config, scenario) = (&loaded.config, &loaded.scenario);
    let mut setup = Setup::new(scenario)?;
    // The NMPC's barrier rows keep the estimated bodies clear by the estimate's error on top: a fixed part
    // here, and k σ of the estimates' uncertainty tick by tick (nmpc_loop::Margin).
    setup.model.cbf.d_thr += config.safety.estimation_margin_m;
    let margin = Margin {
        base: setup.model.cbf.d_thr,
        sigmas: config.safety.margin_sigmas,
        hold_std: config.safety.hold_position_std_m,
    };
    // `[controller] estimate_payload`: the NMPC's model follows the estimate (nmpc_loop).
    let payload = setup.payload_estimator()?;
    let (desc, model) = (setup.desc, setup.model);
    let x_start = setup.start_pose(&model.team);
    let stop = Stop::default();
    stop.install()
        .context("installing the SIGINT and keyboard stops")?;
    let shared = Arc::new(Shared::new(stop.clone()));
    // About four seconds of records (1060 a second), 4 MB.
    let (sink, writer) = telemetry::channel(4096);

    let header = json!({ "config": config, "scenario": scenario, "nmpc_hz": 1.0 / TS });
    let out_dir = out.to_path_buf();
    let writer = std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || writer.run(&out_dir, &header))?;

    let mut estimates_out = Vec::new();
    let mut plans_in = Vec::new();
    let mut loops = Vec::new();
    let period = Duration::from_secs_f64(1.0 / config.runtime.wbc_hz);
    for (i, r) in config.robot.iter().enumerate() {
        let address = interface_address(&r.interface).with_context(|| format!("robot `{}`", r.name))?;
        let participant = tandem_dds::participant(r.domain, address)
            .with_context(|| format!("robot `{}`: DDS on domain {}", r.name, r.domain))?;
        if config.runtime.release_mode {
            let code = release(&participant, &r.name, config.runtime.connect_timeout_s).with_context(|| {
                format!(
                    "robot `{}`: releasing the sport mode (runtime.release_mode = false skips this for a robot \
                     without one)",
                    r.name
                )
            })?;
            sink.event(Some(i), 0.0, EventKind::ReleaseMode { code });
            if code != 0 {
                bail!(
                    "robot `{}`: motion_switcher ReleaseMode failed with code {code}",
                    r.name
                );
            }
        }
        let link = tandem_dds::ControllerLink::on(&participant)
            .with_context(|| format!("robot `{}`: rt/lowstate, rt/lowcmd", r.name))?;
        let pose = r
            .pose
            .as_ref()
            .map(|p| PoseInput::on(&participant, p))
            .transpose()
            .with_context(|| format!("robot `{}`", r.name))?;
        let wbc = Wbc::carrying(
            &desc,
            model.team.gravity,
            model.friction,
            model.team.robot_mount,
            r.gains.wbc(),
            period.as_secs_f64(),
        );
        let wbc = Box::new(wbc.map_err(|e| anyhow::anyhow!("robot `{}`: WBC: {e:?}", r.name))?);
        let o = state_offset(i);
        let start: [f64; 12] = core::array::from_fn(|k| x_start[o + k]);
        let (est_in, est_out) = triple_buffer::triple_buffer(&Estimate {
            t: 0.0,
            x: start,
            position_std: EstimatorParams::default().localization.initial_std,
            feet: [None; LEGS],
            impulse: None,
        });
        let (plan_in, plan_out) = triple_buffer::triple_buffer(&None);
        estimates_out.push(est_out);
        plans_in.push(plan_in);
        loops.push((
            participant,
            RobotLoop {
                index: i,
                link,
                desc,
                gravity: model.team.gravity,
                wbc,
                follower: PlanFollower::new(desc.foot_radius, scenario.gait.swing_height_m),
                limits: config.safety.limits(),
                contact_force: r.contact_force,
                rolling_radius: r.rolling_radius_m.unwrap_or(desc.foot_radius),
                pose,
                touchdown_settle: r
                    .touchdown_settle_s
                    .unwrap_or(EstimatorParams::default().touchdown_settle),
                sequence: Sequence {
                    stand_up_s: config.runtime.stand_up_s,
                    stand_up_kp: config.runtime.stand_up_kp,
                    stand_up_kd: config.runtime.stand_up_kd,
                    settle_s: config.runtime.settle_s,
                    connect_timeout_s: config.runtime.connect_timeout_s,
                    settle_mass: setup.srb.params.mass + 0.5 * model.team.payload.mass,
                },
                period,
                start,
                shared: shared.clone(),
                sink: sink.clone(),
                estimates: est_in,
                plans: plan_out,
                fuse: Fuse::new(inject, i),
            },
        ));
    }

    // From here until the threads are joined, a panic anywhere stops the team.
    install_panic_hook(&stop, &sink);
    let realtime = config.runtime.realtime_priority;
    let mut handles = Vec::new();
    let mut participants = Vec::new();
    for (participant, mut l) in loops {
        participants.push(participant);
        let name = THREADS[l.index];
        handles.push(std::thread::Builder::new().name(name.into()).spawn(move || {
            realtime_priority(realtime, 80);
            let (shared, sink) = (l.shared.clone(), l.sink.clone());
            let exited = || shared.exit.load(Ordering::Relaxed);
            if guard(name, &shared.stop, &sink, exited, || l.run()) {
                l.damp_until_exit();
            }
        })?);
    }
    let mut nmpc = NmpcLoop {
        model,
        margin,
        planner: setup.planner(),
        payload,
        options: setup.options(),
        safety: setup.safety(),
        obstacles: scenario.obstacles.iter().map(|o| o.xy).collect(),
        shared: shared.clone(),
        sink: sink.clone(),
        estimates: vec_to_array(estimates_out)?,
        plans: vec_to_array(plans_in)?,
        budget: Duration::from_secs_f64(config.runtime.nmpc_budget_ms * 1e-3),
        max_failures: config.runtime.solve_failures,
        fuse: Fuse::new(inject, NMPC),
    };
    let nmpc = {
        let (shared, sink) = (shared.clone(), sink.clone());
        std::thread::Builder::new()
            .name(THREADS[NMPC].into())
            .spawn(move || {
                realtime_priority(realtime, 70);
                let exited = || shared.exit.load(Ordering::Relaxed) || shared.stop.reason().is_some();
                guard(THREADS[NMPC], &shared.stop, &sink, exited, || nmpc.run());
            })?
    };

    let started = Instant::now();
    eprintln!("tandem-go2: running; Enter, `e` or Ctrl-C stops the team (damping)");
    // The supervisor: the run's end, and the threads' heartbeats (a stall of any, or of this one, stops
    // the team); the threads' deaths stop it from their own guards.
    let stall_limit = config.runtime.stall_limit_ms * 1e-3;
    let mut watch = Watch::new();
    while stop.reason().is_none() {
        if duration.is_some_and(|d| started.elapsed().as_secs_f64() >= d) {
            stop.request(Reason::EndOfRun);
        }
        watch.look(&shared.beats, stall_limit, &stop, &sink);
        std::thread::sleep(Duration::from_millis(5));
    }
    let reason = stop.reason().map_or("?", Reason::as_str);
    eprintln!("tandem-go2: stop ({reason}): damping");
    sink.event(None, started.elapsed().as_secs_f64(), EventKind::Stop { reason });
    std::thread::sleep(GRACE);
    shared.exit.store(true, Ordering::Relaxed);
    // The threads' own failures were reported by their guards; what is left is a panic while damping.
    for h in handles {
        if h.join().is_err() {
            bail!("a robot loop panicked while damping");
        }
    }
    nmpc.join()
        .map_err(|_| anyhow::anyhow!("the NMPC loop's guard panicked"))?;
    remove_panic_hook();
    drop(sink);
    drop(participants);
    let summary = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the telemetry writer panicked"))??;
    Ok(summary)
}

fn vec_to_array<T>(v: Vec<T>) -> Result<[T; ROBOTS]> {
    v.try_into().map_err(|_| anyhow::anyhow!("a team is two robots"))
}

/// Asks for SCHED_FIFO at `priority` for the calling thread; a refusal (no CAP_SYS_NICE) is a warning.
fn realtime_priority(wanted: bool, priority: i32) {
    if !wanted {
        return;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        eprintln!(
            "tandem-go2: warning: SCHED_FIFO refused ({}); running at normal priority",
            std::io::Error::last_os_error()
        );
    }
}

/// Releases the robot's sport mode over `motion_switcher`: CheckMode, ReleaseMode, CheckMode again until
/// no controller is active (the Go2 takes a moment to lie down). Returns ReleaseMode's status code.
fn release(participant: &DomainParticipant, name: &str, timeout_s: f64) -> Result<i32> {
    let timeout = Duration::from_secs_f64(timeout_s);
    let mut client = MotionSwitcherClient::on(participant)?;
    let mode = |r: &tandem_core::wire::rpc::Response| Mode::parse(&r.data);
    let before = client.check_mode(timeout)?;
    eprintln!(
        "tandem-go2: {name}: motion_switcher CheckMode: {:?}",
        mode(&before)
    );
    let answer = client.release_mode(timeout)?;
    let code = answer.header.status.code;
    eprintln!("tandem-go2: {name}: motion_switcher ReleaseMode answered {code}");
    if code != 0 {
        return Ok(code);
    }
    let deadline = Instant::now() + timeout;
    loop {
        let now = client.check_mode(timeout)?;
        match mode(&now) {
            Some(m) if m.released() => {
                eprintln!("tandem-go2: {name}: sport mode released");
                return Ok(code);
            }
            other if Instant::now() > deadline => {
                bail!("still in mode {other:?} {timeout_s} s after ReleaseMode")
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}
