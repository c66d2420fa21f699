//! Robot bridge: joint plans to KUKA LWR commands over FRI 1.x.
//!
//! [`config`] is the bridge's configuration as data (TOML, `print-config`). The pure parts: [`fri`] is the wire codec and the remote's reply rule; [`sim`] a deterministic
//! simulation of the LWR controller's side of FRI; [`safety`] the limits every command obeys;
//! [`plan`] the validation and playback of `JointPlan`s; [`bridge`] the core of the bridge (a
//! measurement, the plans and the time in, the answer and the state out); [`status`] the
//! messages the node publishes (joint state with the board point, bridge status, refused plans)
//! and the checks of its other inputs. The shell: [`link`] runs the core and the simulated
//! controller on their own (real-time) threads over UDP, and [`node`] joins zenoh (plans and
//! board poses in; joint state, bridge status and refused plans out).

pub mod bridge;
pub mod config;
pub mod fri;
pub mod link;
#[cfg(feature = "node")]
pub mod node;
pub mod plan;
pub mod safety;
pub mod sim;
pub mod status;
