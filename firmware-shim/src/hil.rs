//! The controller's end of the hardware-in-the-loop link: it answers the host's envelopes as the board
//! would run the controller — the hello with its own, the [`Setup`] by taking the scenario's planner and
//! the NMPC's options, each [`TeamState`] by planning from the measurement and solving the NMPC, answered
//! with the [`Plan`]. Board glue (`src/bin/hil.rs`) feeds it the UART's frames; the host's tests feed it
//! envelopes directly.
//!
//! The server works as `tandem-sim run`'s in-process controller does, in the same order (the measured
//! stance feet into the planner, the problem, a cold solve first and after a failed one, warm from the
//! shifted plan otherwise), so that the same measurements give the same plans bit for bit.

use tandem_core::control::planner::Planner;
use tandem_core::control::reconstruct::payload_state;
use tandem_core::control::safety::Fault;
use tandem_core::math::vec3::V3;
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{state_offset, NX, PAYLOAD};
use tandem_core::nmpc::{Nmpc, Start};
use tandem_core::wire::link::messages::{
    decode_message, encode_message, FaultReport, Hello, Message, Plan, Setup, TeamState,
};
use tandem_core::wire::link::{Frame, Kind, LinkError};

/// The controller's end of the link between envelopes.
pub struct Server {
    planner: Option<Planner>,
    cold: bool,
    seq: u16,
}

impl Default for Server {
    fn default() -> Self {
        Server::new()
    }
}

impl Server {
    /// A server before the host's setup: it answers states with a team fault until a setup arrives.
    pub const fn new() -> Server {
        Server {
            planner: None,
            cold: true,
            seq: 0,
        }
    }

    /// Answers `frame`: the answer's envelope into `out`, its length returned; `Ok(None)` when the frame
    /// asks for no answer (a setup). A body that does not decode as its kind's message, or a kind the
    /// controller does not take, is refused with the reason.
    pub fn answer(
        &mut self,
        frame: &Frame<'_>,
        nmpc: &mut Nmpc,
        out: &mut [u8],
    ) -> Result<Option<usize>, LinkError> {
        match frame.kind {
            Kind::Hello => {
                decode_message::<Hello>(frame)?;
                self.send(&Hello::ours(), out).map(Some)
            }
            Kind::Setup => {
                let setup: Setup = decode_message(frame)?;
                nmpc.options = setup.options;
                self.planner = Some(setup.planner);
                self.cold = true;
                Ok(None)
            }
            Kind::State => {
                let state: TeamState = decode_message(frame)?;
                match self.plan(&state, nmpc) {
                    Some(plan) => self.send(&plan, out).map(Some),
                    // No setup yet: the controller cannot plan, the team has to stop.
                    None => self
                        .send(
                            &FaultReport {
                                tick: state.tick,
                                robot: None,
                                fault: Fault::Stop,
                            },
                            out,
                        )
                        .map(Some),
                }
            }
            other => Err(LinkError::Unexpected(other)),
        }
    }

    /// The plan from `state`, if the server has a planner.
    fn plan(&mut self, state: &TeamState, nmpc: &mut Nmpc) -> Option<Plan> {
        let planner = self.planner.as_mut()?;
        let mut x = [0.0; NX];
        for (i, robot) in state.robots.iter().enumerate() {
            x[state_offset(i)..state_offset(i) + NX_SRB].copy_from_slice(&robot.x);
            for (l, foot) in robot.feet.iter().enumerate() {
                if let Some(p) = foot {
                    planner.correct_stance_foot(state.tick, i, l, V3::from(*p));
                }
            }
        }
        match state.payload {
            Some(p) => x[state_offset(PAYLOAD)..state_offset(PAYLOAD) + NX_SRB].copy_from_slice(&p),
            None => payload_state(&planner.model.team, &mut x),
        }
        let problem = planner.problem(state.tick, &x);
        let info = nmpc.solve(&problem, if self.cold { Start::Cold } else { Start::Shifted });
        self.cold = info.status.outcome().failed();
        Some(Plan::new(state.tick, &info, &nmpc.trajectory()))
    }

    /// `msg` in the next envelope of this end.
    fn send<M: Message>(&mut self, msg: &M, out: &mut [u8]) -> Result<usize, LinkError> {
        let n = encode_message(self.seq, msg, out)?;
        self.seq = self.seq.wrapping_add(1);
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{options, planner};
    use tandem_core::control::planner::team_pose;
    use tandem_core::nmpc::Mode;
    use tandem_core::wire::link::messages::RobotMeasurement;
    use tandem_core::wire::link::{decode, MAX_FRAME};

    /// `msg`'s envelope, decoded back into a frame and answered by `server`; the answer's envelope.
    fn ask<M: Message>(server: &mut Server, nmpc: &mut Nmpc, msg: &M) -> Result<Option<Vec<u8>>, LinkError> {
        let mut env = [0u8; MAX_FRAME];
        let n = encode_message(0, msg, &mut env).unwrap();
        let mut out = [0u8; MAX_FRAME];
        Ok(server
            .answer(&decode(&env[..n]).unwrap(), nmpc, &mut out)?
            .map(|m| out[..m].to_vec()))
    }

    /// Hello, then a state before any setup (a team fault), the setup, and states answered with the plans
    /// the solver gives the same problems here; bodies that do not decode are refused.
    #[test]
    fn the_server_plans_as_the_host_would() {
        let mut server = Server::new();
        let mut nmpc = Box::new(Nmpc::new(options(Mode::Converged)));
        let hello = ask(&mut server, &mut nmpc, &Hello::ours()).unwrap().unwrap();
        assert_eq!(
            decode_message::<Hello>(&decode(&hello).unwrap()),
            Ok(Hello::ours())
        );

        let planner = planner().unwrap();
        let x = team_pose(
            &planner.model.team,
            [0.0, 0.0],
            0.0,
            planner.line.robot_height,
            [0.0; 2],
        );
        let state = |tick: u64, x: &[f64; NX]| TeamState {
            tick,
            t: 0.0,
            phase: 0.0,
            robots: core::array::from_fn(|i| RobotMeasurement {
                x: core::array::from_fn(|c| x[state_offset(i) + c]),
                position_std: 0.0,
                q: [0.0; 12],
                qd: [0.0; 12],
                feet: [None; 4],
            }),
            payload: None,
        };
        let early = ask(&mut server, &mut nmpc, &state(0, &x)).unwrap().unwrap();
        let fault: FaultReport = decode_message(&decode(&early).unwrap()).unwrap();
        assert_eq!((fault.robot, fault.fault), (None, Fault::Stop));

        let setup = Setup {
            planner: planner.clone(),
            options: options(Mode::Converged),
        };
        assert_eq!(ask(&mut server, &mut nmpc, &setup), Ok(None));
        let mut reference = planner;
        let mut solver = Box::new(Nmpc::new(options(Mode::Converged)));
        let mut x_ref = x;
        for tick in 0..3 {
            let answer = ask(&mut server, &mut nmpc, &state(tick, &x_ref))
                .unwrap()
                .unwrap();
            let plan: Plan = decode_message(&decode(&answer).unwrap()).unwrap();
            let mut x_full = x_ref;
            payload_state(&reference.model.team, &mut x_full);
            let problem = reference.problem(tick, &x_full);
            let start = if tick == 0 { Start::Cold } else { Start::Shifted };
            let info = solver.solve(&problem, start);
            assert_eq!(plan, Plan::new(tick, &info, &solver.trajectory()), "tick {tick}");
            x_ref = solver.trajectory().x[1];
        }

        let mut env = [0u8; MAX_FRAME];
        let n = tandem_core::wire::link::encode(Kind::State, 9, &[1, 2, 3], &mut env).unwrap();
        let mut out = [0u8; MAX_FRAME];
        assert_eq!(
            server.answer(&decode(&env[..n]).unwrap(), &mut nmpc, &mut out),
            Err(LinkError::Body)
        );
        let n = tandem_core::wire::link::encode(Kind::Plan, 10, &[], &mut env).unwrap();
        assert_eq!(
            server.answer(&decode(&env[..n]).unwrap(), &mut nmpc, &mut out),
            Err(LinkError::Unexpected(Kind::Plan))
        );
    }
}
