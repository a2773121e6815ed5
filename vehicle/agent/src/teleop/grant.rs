//! The control grant: at most one tower holds it, identified by a random
//! token; it expires when no valid command renews it, and can be released.
//!
//! A tower's id is public (every state sample names the holder), so an id
//! is never proof: re-acquiring a live grant needs its current token.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;

/// The current grant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grant {
    /// Tower id of the holder.
    pub holder: String,
    /// Token every command must carry (never 0).
    pub token: u64,
    /// Expiry time, milliseconds of vehicle time.
    pub expires_at_ms: u64,
}

/// Why a grant request was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// Another tower holds a live grant.
    #[error("held by {0}")]
    HeldByOther(String),
    /// Release or resume from a tower that does not hold the grant.
    #[error("not the grant holder")]
    NotHolder,
    /// Token does not match the grant.
    #[error("bad token")]
    BadToken,
    /// The safety driver has control.
    #[error("vehicle in manual mode")]
    Manual,
    /// The request is not understood.
    #[error("malformed request")]
    Malformed,
    /// Nothing to resume from.
    #[error("not in safe stop")]
    NotStopped,
    /// The vehicle is still braking in its SafeStop.
    #[error("not at standstill")]
    NotStandstill,
    /// The drive-by-wire box is not healthy (starting, faulted, silent).
    #[error("drive-by-wire not healthy")]
    DbwUnhealthy,
    /// The tower's clock offset is unknown or too uncertain.
    #[error("clock offset unknown or too uncertain")]
    ClockUnsynchronised,
    /// The safety driver took over and let go: only their engage resumes.
    #[error("awaiting the safety driver's engage")]
    AwaitingEngage,
    /// Leaving this SafeStop needs a token the request does not carry: the
    /// last holder's, or a fresh grant.
    #[error("no authority to leave this safe stop")]
    NoAuthority,
    /// The assistance request answered is no longer open (another tower
    /// took it, or its cause cleared).
    #[error("assistance request no longer open")]
    RequestNotOpen,
    /// Hand-back refused: the localizer is lost, not started, or too uncertain.
    #[error("hand-back refused: not localized")]
    NotLocalized,
    /// Hand-back refused: the vehicle is off its route.
    #[error("hand-back refused: off the route ({0})")]
    OffRoute(String),
    /// Hand-back refused: autonomy has no fresh feasible plan from here.
    #[error("hand-back refused: no feasible plan")]
    NoFeasiblePlan,
}

impl Refusal {
    /// Stable counter name.
    pub fn reason(&self) -> &'static str {
        match self {
            Refusal::HeldByOther(_) => "held_by_other",
            Refusal::NotHolder => "not_holder",
            Refusal::BadToken => "bad_token",
            Refusal::Manual => "manual",
            Refusal::Malformed => "malformed",
            Refusal::NotStopped => "not_stopped",
            Refusal::NotStandstill => "not_standstill",
            Refusal::DbwUnhealthy => "dbw_unhealthy",
            Refusal::ClockUnsynchronised => "clock_unsynchronised",
            Refusal::AwaitingEngage => "awaiting_engage",
            Refusal::NoAuthority => "no_authority",
            Refusal::RequestNotOpen => "request_not_open",
            Refusal::NotLocalized => "not_localized",
            Refusal::OffRoute(_) => "off_route",
            Refusal::NoFeasiblePlan => "no_feasible_plan",
        }
    }
}

/// Grants control to one tower at a time.
#[derive(Debug, Clone)]
pub struct GrantManager {
    expiry_ms: u64,
    current: Option<Grant>,
    rng: ChaCha20Rng,
}

impl GrantManager {
    /// New manager; `seed` makes tokens reproducible in tests (the agent seeds
    /// it from the OS so tokens cannot be guessed).
    pub fn new(expiry_ms: u64, seed: u64) -> Self {
        Self {
            expiry_ms,
            current: None,
            rng: ChaCha20Rng::seed_from_u64(seed),
        }
    }

    /// Grant expiry without renewal, ms.
    pub fn expiry_ms(&self) -> u64 {
        self.expiry_ms
    }

    /// The live grant, if any.
    pub fn current(&self) -> Option<&Grant> {
        self.current.as_ref()
    }

    /// Grants control to `tower` at `now_ms`. While a grant is live only its
    /// holder may re-acquire, and only with the current `token` (a tower
    /// that lost its token waits for the grant to lapse); it gets a fresh
    /// token and the old one stops working.
    pub fn acquire(&mut self, now_ms: u64, tower: &str, token: u64) -> Result<Grant, Refusal> {
        self.expire(now_ms);
        if let Some(g) = &self.current {
            if g.holder != tower {
                return Err(Refusal::HeldByOther(g.holder.clone()));
            }
            if g.token != token {
                return Err(Refusal::BadToken);
            }
        }
        let mut token = 0;
        while token == 0 {
            token = self.rng.gen();
        }
        let g = Grant {
            holder: tower.to_owned(),
            token,
            expires_at_ms: now_ms + self.expiry_ms,
        };
        self.current = Some(g.clone());
        Ok(g)
    }

    /// Releases the grant held by `tower` with `token`.
    pub fn release(&mut self, tower: &str, token: u64) -> Result<Grant, Refusal> {
        match &self.current {
            Some(g) if g.holder != tower => Err(Refusal::NotHolder),
            Some(g) if g.token != token => Err(Refusal::BadToken),
            Some(_) => Ok(self.current.take().expect("checked")),
            None => Err(Refusal::NotHolder),
        }
    }

    /// A valid command from the holder renews the grant.
    pub fn renew(&mut self, now_ms: u64) {
        if let Some(g) = &mut self.current {
            g.expires_at_ms = now_ms + self.expiry_ms;
        }
    }

    /// Drops the grant if it expired; returns it when it did.
    pub fn expire(&mut self, now_ms: u64) -> Option<Grant> {
        if self.current.as_ref().is_some_and(|g| now_ms >= g.expires_at_ms) {
            self.current.take()
        } else {
            None
        }
    }

    /// Revokes any grant (safety driver took over).
    pub fn revoke(&mut self) -> Option<Grant> {
        self.current.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time() {
        let mut m = GrantManager::new(2000, 1);
        let g = m.acquire(0, "rct-a", 0).unwrap();
        assert_ne!(g.token, 0);
        assert_eq!(m.acquire(10, "rct-b", 0), Err(Refusal::HeldByOther("rct-a".into())));
    }

    #[test]
    fn reacquiring_a_held_grant_needs_its_token_not_just_the_name() {
        let mut m = GrantManager::new(2000, 1);
        let a = m.acquire(0, "rct-a", 0).unwrap();
        // The hijack: the holder's name, read from the state stream.
        assert_eq!(m.acquire(5, "rct-a", 0), Err(Refusal::BadToken));
        assert_eq!(m.acquire(5, "rct-a", a.token ^ 1), Err(Refusal::BadToken));
        assert_eq!(m.current().unwrap().token, a.token, "the holder keeps driving");
        let b = m.acquire(5, "rct-a", a.token).unwrap();
        assert_ne!(a.token, b.token);
        assert_eq!(m.current().unwrap().token, b.token);
        // Once it lapsed, the name is enough again.
        assert!(m.acquire(5000, "rct-a", 0).is_ok());
    }

    #[test]
    fn expires_unless_renewed() {
        let mut m = GrantManager::new(2000, 1);
        m.acquire(0, "rct-a", 0).unwrap();
        m.renew(1500);
        assert!(m.expire(3000).is_none());
        assert!(m.expire(3500).is_some());
        assert!(m.acquire(3600, "rct-b", 0).is_ok());
    }

    #[test]
    fn release_needs_holder_and_token() {
        let mut m = GrantManager::new(2000, 1);
        let g = m.acquire(0, "rct-a", 0).unwrap();
        assert_eq!(m.release("rct-b", g.token), Err(Refusal::NotHolder));
        assert_eq!(m.release("rct-a", g.token ^ 1), Err(Refusal::BadToken));
        assert!(m.release("rct-a", g.token).is_ok());
        assert!(m.current().is_none());
        assert_eq!(m.release("rct-a", g.token), Err(Refusal::NotHolder));
    }

    #[test]
    fn tokens_are_deterministic_by_seed() {
        let t = |seed| GrantManager::new(1, seed).acquire(0, "x", 0).unwrap().token;
        assert_eq!(t(7), t(7));
        assert_ne!(t(7), t(8));
    }
}
