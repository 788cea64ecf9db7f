//! The MuJoCo full-order plant (cargo feature `mujoco`): two robots and the payload as MuJoCo bodies.
//!
//! - [`scene`]: the MJCF of the team, generated from a [`tandem_core::robot::RobotDescription`] and the
//!   payload and mount parameters ([`SceneParams`]): one source of truth with the SRB plant and the NMPC.
//! - [`estimation`]: the Go2 runtime's state estimation inside the lockstep loop (`run --estimate`).
//! - [`bridge`]: `tandem-sim bridge`, the simulation served as two Go2s over DDS (`rt/lowstate`,
//!   `rt/lowcmd`, the LiDAR odometry `rt/utlidar/robot_odom` modelled by [`lio`]) in real time, for the
//!   controller runtime to run against.
//! - [`sim`]: a thin wrapper over `mujoco-rs` ([`TeamSim`]): load, reset to the keyframe, step, set the 24
//!   joint torques, read every robot's base and joint state (SDK order) and the payload's, converted to
//!   tandem's SRB state convention.
//!
//! Building needs libmujoco: `source tools/setup-mujoco.sh` (sets `MUJOCO_DYNAMIC_LINK_DIR` for the
//! build and `LD_LIBRARY_PATH` for running), then `cargo test -p tandem-sim --features mujoco --release`.

pub mod bridge;
pub mod estimation;
pub mod lio;
pub mod odometry;
pub mod plant;
pub mod scene;
pub mod sim;

pub use plant::MujocoPlant;
pub use scene::{SceneError, SceneParams};
pub use sim::{BodyState, RobotState, SimError, TeamSim};
