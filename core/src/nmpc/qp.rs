//! QP mode: the NMPC problem with its constraints frozen at one linearization point.
//!
//! The cost is already quadratic, so freezing the dynamics, coupling and barrier rows at a point gives a
//! convex QP. The interior-point solver runs on it unchanged (its Gauss–Newton Hessian is then exact), which
//! lets its linear algebra be checked against an independent QP solver, and serves QP uses of the solver.

use super::layout::{StageLayout, NRF};
use super::stage::{self, planar_indices, StageJacobians, StageRows, StageValues};
use crate::model::barrier::BODIES;
use crate::model::problem::{Problem, Trajectory, HORIZON, MAX_OBSTACLES};
use crate::model::team::{NU, NX};

const N: usize = HORIZON;

/// A problem's constraint functions linearized at `point` (large: keep it off the stack). Build it with
/// [`QpLinearization::linearize`]: the factorization relies on each stage's `a` being block diagonal per
/// body (each body's dynamics depends on its own state), which the model's Jacobians are.
#[derive(Clone)]
pub struct QpLinearization {
    pub point: Trajectory,
    pub stages: [StageJacobians; N],
    pub rows: [StageRows; N],
}

impl QpLinearization {
    pub const ZERO: QpLinearization = QpLinearization {
        point: Trajectory {
            x: [[0.0; NX]; N + 1],
            u: [[0.0; NU]; N],
        },
        stages: [StageJacobians::ZERO; N],
        rows: [StageRows::ZERO; N],
    };

    /// Linearizes `problem` at `point`, in place.
    pub fn linearize(&mut self, problem: &Problem, point: &Trajectory) {
        self.point = point.clone();
        for k in 0..N {
            let layout = StageLayout::new(&problem.stages[k], problem.obstacles.len());
            stage::jacobians(
                &problem.model,
                &problem.stages[k],
                &point.x[k],
                &point.u[k],
                true,
                &mut self.stages[k],
            );
            stage::rows(
                problem,
                &layout,
                &point.x[k],
                &point.u[k],
                &point.x[k + 1],
                &mut self.rows[k],
            );
        }
    }

    /// The frozen dynamics and coupling rows at `(x, u)` of stage `k`.
    pub fn values(&self, k: usize, x: &[f64; NX], u: &[f64; NU]) -> StageValues {
        let j = &self.stages[k];
        let (x0, u0) = (&self.point.x[k], &self.point.u[k]);
        let mut v = j.values;
        for i in 0..NX {
            let row: f64 = (0..NX).map(|c| j.a[i][c] * (x[c] - x0[c])).sum::<f64>()
                + (0..NU).map(|c| j.b[i][c] * (u[c] - u0[c])).sum::<f64>();
            v.f[i] += row;
        }
        for i in 0..v.c.len() {
            let row: f64 = (0..NX).map(|c| j.cx[i][c] * (x[c] - x0[c])).sum::<f64>()
                + (0..NU).map(|c| j.cu[i][c] * (u[c] - u0[c])).sum::<f64>();
            v.c[i] += row;
        }
        v
    }

    /// Rows of stage `k` at `(x_k, u_k, x_{k+1})`: friction rows as ever (they are linear), barrier rows
    /// along their frozen gradients.
    #[allow(clippy::too_many_arguments)]
    pub fn rows(
        &self,
        problem: &Problem,
        layout: &StageLayout,
        k: usize,
        x: &[f64; NX],
        u: &[f64; NU],
        x_next: &[f64; NX],
        out: &mut StageRows,
    ) {
        stage::rows(problem, layout, x, u, x_next, out);
        let frozen = &self.rows[k];
        let (x0, x1) = (&self.point.x[k], &self.point.x[k + 1]);
        for b in 0..BODIES {
            let idx = planar_indices(b);
            for l in 0..MAX_OBSTACLES {
                let slot = super::layout::barrier_row(b, l);
                if !layout.active[slot] {
                    continue;
                }
                let j = slot - NRF;
                let mut g = frozen.g[slot];
                for i in 0..4 {
                    g += frozen.ga[j][i] * (x[idx[i]] - x0[idx[i]])
                        + frozen.gb[j][i] * (x_next[idx[i]] - x1[idx[i]]);
                }
                out.g[slot] = g;
                out.ga[j] = frozen.ga[j];
                out.gb[j] = frozen.gb[j];
            }
        }
    }
}
