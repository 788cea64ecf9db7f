//! The `eval` command: score a candidate solution of an instance and report it for people and programs.

use serde::Serialize;
use std::fmt::Write;
use tandem_core::model::eval::Evaluation;

/// The `--json` report of `eval`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub cost: f64,
    pub cost_breakdown: CostBreakdownJson,
    pub violations: ViolationsJson,
    pub max_violation: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct CostBreakdownJson {
    pub stage_state: f64,
    pub terminal: f64,
    pub grf: f64,
    pub lambda: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ViolationsJson {
    pub dynamics: f64,
    pub coupling: f64,
    pub friction: f64,
    pub barrier: f64,
    pub initial_state: f64,
}

impl From<&Evaluation> for EvalReport {
    fn from(e: &Evaluation) -> Self {
        let (c, v) = (&e.cost, &e.violations);
        EvalReport {
            cost: c.total(),
            cost_breakdown: CostBreakdownJson {
                stage_state: c.stage_state,
                terminal: c.terminal,
                grf: c.grf,
                lambda: c.lambda,
            },
            violations: ViolationsJson {
                dynamics: v.dynamics,
                coupling: v.coupling,
                friction: v.friction,
                barrier: v.barrier,
                initial_state: v.initial_state,
            },
            max_violation: v.max(),
        }
    }
}

impl EvalReport {
    /// A table for the terminal.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let c = &self.cost_breakdown;
        let v = &self.violations;
        let _ = writeln!(s, "cost                {:.10e}", self.cost);
        for (name, val) in [
            ("stage state", c.stage_state),
            ("terminal", c.terminal),
            ("GRF", c.grf),
            ("lambda", c.lambda),
        ] {
            let _ = writeln!(s, "  {name:<17} {val:.10e}");
        }
        let _ = writeln!(s, "largest violation   {:.3e}", self.max_violation);
        for (name, val, unit) in [
            ("dynamics", v.dynamics, "state units"),
            ("coupling", v.coupling, "m/s^2"),
            ("friction", v.friction, "N"),
            ("barrier", v.barrier, "m"),
            ("initial state", v.initial_state, "state units"),
        ] {
            let _ = writeln!(s, "  {name:<17} {val:.3e}  ({unit})");
        }
        s
    }
}
