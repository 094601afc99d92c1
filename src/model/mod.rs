//! The model of `docs/model.md`: plant, reference trajectories, controllers and
//! metrics, generic over the float type (f64 reference, f32 for comparison with the GPU).

pub mod arm;
pub mod controller;
pub mod fastmath;
pub mod metrics;
pub mod observer;
pub mod real;
pub mod reference;
pub mod sim;

pub use arm::{Arm, ArmParams, State, Trig};
pub use controller::{ControllerConfig, ControllerKind, InputGain};
pub use metrics::Metrics;
pub use real::Real;
pub use reference::{RefTable, Reference};
pub use sim::{InstanceSpec, SimConfig, TraceRow, simulate};
