//! The controller a scenario asks for, derived once: the robot description and its SRB, what the NMPC
//! believes (`ModelParams`), the standing height, the start and the planner. The simulator's plants and the
//! Linux runtime build one [`Setup`] per scenario and take everything from it, so that a scenario runs the
//! same controller on every host.

use crate::scenario::Scenario;
use anyhow::Result;
use tandem_core::control::gait::{Footholds, Trot};
use tandem_core::control::payload::{PayloadEstimator, PayloadFilter};
use tandem_core::control::planner::{nominal_feet, stand_height, team_pose, Line, Planner};
use tandem_core::model::barrier::CbfParams;
use tandem_core::model::problem::ModelParams;
use tandem_core::model::team::{TeamParams, NX};
use tandem_core::nmpc::Options;
use tandem_core::robot::{DerivedSrb, RobotDescription};

/// The NMPC's sample time (s): the paper's 60 Hz.
pub const TS: f64 = 1.0 / 60.0;

/// What every host derives from a scenario.
#[derive(Clone, Debug)]
pub struct Setup<'s> {
    pub scenario: &'s Scenario,
    /// The robot description the scenario names.
    pub desc: RobotDescription,
    /// Its single-rigid-body parameters.
    pub srb: DerivedSrb,
    /// What the NMPC believes ([`Scenario::controller_model`] at [`TS`]). A host may tighten it (the runtime
    /// adds its estimation margin to the barrier distance) before building the [`Setup::planner`].
    pub model: ModelParams,
    /// The robots' CoM height standing at the home pose (m).
    pub stand_height: f64,
}

impl<'s> Setup<'s> {
    /// Derives the setup of `scenario`; errors name the part of the scenario that is wrong.
    pub fn new(scenario: &'s Scenario) -> Result<Setup<'s>> {
        let desc = scenario.robot.description();
        let srb = desc
            .srb()
            .map_err(|e| anyhow::anyhow!("robot description: {e:?}"))?;
        let model = scenario.controller_model(&desc, srb.params, TS)?;
        Ok(Setup {
            scenario,
            desc,
            srb,
            model,
            stand_height: stand_height(&desc, &srb),
        })
    }

    /// The true bodies a simulated plant integrates: `[plant]` keys over the controller's.
    pub fn truth(&self) -> Result<TeamParams> {
        self.scenario.plant_team(self.srb.params, TS)
    }

    /// The team's start: level, at rest, the payload at `start.payload_xy` with yaw `start.yaw`, the robots
    /// where `team`'s mounts put them — the controller's model for an estimate of the start, the
    /// [`Setup::truth`] for a simulated plant's.
    pub fn start_pose(&self, team: &TeamParams) -> [f64; NX] {
        let s = &self.scenario.start;
        team_pose(team, s.payload_xy, s.yaw, self.stand_height, [0.0; 2])
    }

    /// The planner the scenario asks for, on [`Setup::model`]: its trot, footholds, line and obstacles.
    pub fn planner(&self) -> Planner {
        let s = self.scenario;
        let g = &s.gait;
        Planner::new(
            self.model,
            Trot::from_seconds(g.period_s, g.stand_s, TS),
            Footholds {
                nominal: nominal_feet(&self.desc, &self.srb),
                gain: g.raibert_gain,
                reach: g.reach_m,
            },
            Line {
                start: s.start.payload_xy,
                goal: s.goal.payload_xy,
                v_des: s.v_des,
                lead: s.controller.lead_m,
                robot_height: self.stand_height,
                goal_tolerance: s.goal.tolerance_m,
            },
            s.obstacles.iter().map(|o| o.xy).collect(),
        )
    }

    /// The NMPC's options from `[controller]`.
    pub fn options(&self) -> Options {
        Options {
            max_iter: self.scenario.controller.max_iter,
            mode: self.scenario.controller.nmpc_mode(),
            tol: self.scenario.controller.tol,
            simd: self.scenario.controller.dense_products.simd(),
            ..Options::default()
        }
    }

    /// The payload estimator `[controller] estimate_payload` asks for, on [`Setup::model`]'s payload and
    /// within `payload_mass_bounds`; `None` when the model stays fixed.
    pub fn payload_estimator(&self) -> Result<Option<PayloadEstimator>> {
        let c = &self.scenario.controller;
        if !c.estimate_payload {
            return Ok(None);
        }
        let filter = PayloadFilter {
            mass_bounds: c.payload_mass_bounds,
            ..PayloadFilter::DEFAULT
        };
        // The scenario's checks refuse what the estimator would (bounds out of order or range, the model's
        // mass outside them), naming the key; this is their last line.
        PayloadEstimator::new(&self.model, filter)
            .map(Some)
            .map_err(|e| anyhow::anyhow!("key `controller.payload_mass_bounds`: {e:?}"))
    }

    /// `h` as the scenario defines safety: its `d_thr`, without the margin the NMPC's rows carry on top.
    pub fn safety(&self) -> CbfParams {
        CbfParams {
            d_thr: self.scenario.d_thr,
            ..self.model.cbf
        }
    }
}
