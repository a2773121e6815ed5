//! Keyboard driving in the terminal (raw mode). Arrow keys steer and work
//! the pedals in steps; the targets persist until changed, like a throttle
//! lever. Needs a terminal on stdin.
use super::{DriverInput, InputSource, OperatorRequest};
use crossterm::event::{self, Event, KeyCode, KeyEventKind};
use std::sync::{Arc, Mutex};
use tandem_common::msg::VehicleState;
use tandem_common::sync::lock;

/// Help line printed when keyboard driving starts.
pub const HELP: &str =
    "keys: ←/→ steer, ↑ accelerate, ↓ brake, space full brake, c centre, g take control, a accept assistance, r release to autonomy, h stop and hold, q quit";

/// Keyboard step sizes (`[keyboard]` in `config/tower.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyboardParams {
    /// Steering change per key press, radians.
    pub steer_step_rad: f64,
    /// Acceleration change per key press, m/s².
    pub accel_step_mps2: f64,
    /// Largest steering, radians.
    pub max_steering_rad: f64,
    /// Largest acceleration, m/s².
    pub max_accel_mps2: f64,
    /// Full-brake deceleration (positive), m/s².
    pub max_decel_mps2: f64,
}

#[derive(Default)]
struct Shared {
    input: DriverInput,
    requests: Vec<OperatorRequest>,
}

/// Keyboard input; reads keys on its own thread.
pub struct Keyboard {
    shared: Arc<Mutex<Shared>>,
    _raw: RawMode,
}

struct RawMode;

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

impl Keyboard {
    /// Switches the terminal to raw mode and starts reading keys.
    pub fn start(params: KeyboardParams) -> std::io::Result<Self> {
        crossterm::terminal::enable_raw_mode()?;
        let raw = RawMode;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let s = shared.clone();
        std::thread::Builder::new()
            .name("keyboard".into())
            .spawn(move || loop {
                let Ok(Event::Key(k)) = event::read() else {
                    continue;
                };
                if k.kind == KeyEventKind::Release {
                    continue;
                }
                tracing::debug!(key = ?k.code, modifiers = ?k.modifiers, "key");
                let mut g = lock(&s);
                let i = &mut g.input;
                match k.code {
                    KeyCode::Left => {
                        i.steering_rad = (i.steering_rad + params.steer_step_rad).min(params.max_steering_rad)
                    }
                    KeyCode::Right => {
                        i.steering_rad = (i.steering_rad - params.steer_step_rad).max(-params.max_steering_rad)
                    }
                    KeyCode::Up => i.accel_mps2 = (i.accel_mps2 + params.accel_step_mps2).min(params.max_accel_mps2),
                    KeyCode::Down => i.accel_mps2 = (i.accel_mps2 - params.accel_step_mps2).max(-params.max_decel_mps2),
                    KeyCode::Char(' ') => i.accel_mps2 = -params.max_decel_mps2,
                    KeyCode::Char('c') if k.modifiers.contains(event::KeyModifiers::CONTROL) => {
                        g.requests.push(OperatorRequest::Quit);
                        break;
                    }
                    KeyCode::Char('c') => i.steering_rad = 0.0,
                    KeyCode::Char('g') => g.requests.push(OperatorRequest::Acquire),
                    KeyCode::Char('a') => g.requests.push(OperatorRequest::AcceptAssistance),
                    KeyCode::Char('r') => g.requests.push(OperatorRequest::ReleaseToAutonomy),
                    KeyCode::Char('h') => g.requests.push(OperatorRequest::StopAndHold),
                    // Not Esc: a split arrow-key sequence would read as Esc and quit mid-drive.
                    KeyCode::Char('q') => {
                        g.requests.push(OperatorRequest::Quit);
                        break;
                    }
                    _ => {}
                }
            })?;
        Ok(Self { shared, _raw: raw })
    }
}

impl InputSource for Keyboard {
    fn name(&self) -> &'static str {
        "keyboard"
    }

    fn sample(&mut self, _t_s: f64, _state: Option<&VehicleState>) -> DriverInput {
        lock(&self.shared).input
    }

    fn requests(&mut self) -> Vec<OperatorRequest> {
        std::mem::take(&mut lock(&self.shared).requests)
    }
}
