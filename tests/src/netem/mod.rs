//! Link emulation for the degradation tests: two network namespaces (vehicle
//! and tower) joined by TUN devices, with delay, jitter, loss, rate limits,
//! mahimahi traces and outages applied in user space.
//!
//! - [`model`]: the per-direction model (pure, deterministic by seed);
//! - [`profile`]: the `config/links/*.toml` files;
//! - [`link`]: the running link (TUN pumps, namespaces);
//! - [`netns`], [`tun`]: the OS pieces.
pub mod link;
pub mod model;
pub mod netns;
pub mod profile;
pub mod run;
pub mod tun;
