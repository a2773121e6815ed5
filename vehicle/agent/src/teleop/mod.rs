//! Remote driving on the vehicle side: who may drive ([`grant`]), which
//! commands are applied ([`validate`]) and what happens when they stop
//! coming ([`deadman`]). Pure logic with explicit time.
pub mod clock;
pub mod deadman;
pub mod grant;
pub mod rate;
pub mod validate;

pub use clock::{ClockEstimate, ClockParams, ClockSync, SampleOutcome};
pub use deadman::{Deadman, DeadmanParams, Stage};
pub use grant::{Grant, GrantManager, Refusal};
pub use rate::{RateBound, TokenBucket};
pub use validate::{CommandLimits, CommandValidator, RejectReason, ValidCommand};
