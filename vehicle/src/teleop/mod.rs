//! Remote driving on the vehicle side: who may drive ([`grant`]), which
//! commands are applied ([`validate`]) and what happens when they stop
//! coming ([`deadman`]). Pure logic with explicit time.
pub mod deadman;
pub mod grant;
pub mod validate;

pub use deadman::{Deadman, DeadmanParams, Stage};
pub use grant::{Grant, GrantManager, Refusal};
pub use validate::{CommandLimits, CommandValidator, RejectReason, ValidCommand};
