//! Result files (FORMULATION.md): a solver's status, cost and trajectories.

use crate::instance::{fixed, read_json};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tandem_core::model::problem::{Trajectory, HORIZON};
use tandem_core::model::team::{NU, NX};

/// Timing statistics over repeated solves of the same problem (milliseconds).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SolveMs {
    pub median: f64,
    pub mean: f64,
    pub p99: f64,
    pub max: f64,
    pub repeats: usize,
}

/// A result file. Only `x` and `u` are needed to evaluate a candidate; the rest is what a solver reports
/// (absent in hand-made candidates). Unknown fields are kept out of the way, not refused, so files from
/// other solvers with extra diagnostics still load.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResultFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_violation: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kkt_residual: Option<f64>,
    pub x: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve_ms: Option<SolveMs>,
}

impl ResultFile {
    pub fn read(path: &Path) -> Result<Self> {
        read_json(path)
    }

    /// The trajectory, after checking shapes and finiteness.
    pub fn to_trajectory(&self) -> Result<Trajectory> {
        if self.x.len() != HORIZON + 1 {
            bail!(
                "field `x`: expected {} rows (horizon + 1), found {}",
                HORIZON + 1,
                self.x.len()
            );
        }
        if self.u.len() != HORIZON {
            bail!("field `u`: expected {HORIZON} rows, found {}", self.u.len());
        }
        let mut traj = Trajectory {
            x: [[0.0; NX]; HORIZON + 1],
            u: [[0.0; NU]; HORIZON],
        };
        for (k, row) in self.x.iter().enumerate() {
            traj.x[k] = fixed(&format!("x[{k}]"), row)?;
        }
        for (k, row) in self.u.iter().enumerate() {
            traj.u[k] = fixed(&format!("u[{k}]"), row)?;
        }
        traj.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(traj)
    }

    /// A result file holding just a trajectory (the solver fields filled by the caller).
    pub fn from_trajectory(traj: &Trajectory) -> Self {
        ResultFile {
            status: None,
            iterations: None,
            cost: None,
            max_violation: None,
            kkt_residual: None,
            x: traj.x.iter().map(|r| r.to_vec()).collect(),
            u: traj.u.iter().map(|r| r.to_vec()).collect(),
            solve_ms: None,
        }
    }
}
