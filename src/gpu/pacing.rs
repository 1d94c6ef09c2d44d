//! How many steps go into one submit. A submit is the unit the host waits for, and desktop
//! drivers kill long ones: Windows' TDR after 2 s, macOS' command-buffer timeout after a few
//! seconds. A fixed count cannot be right for every scene and adapter (256 steps take
//! milliseconds for a thousand spheres on a workstation GPU and minutes for a million
//! ellipsoids on lavapipe), so the count follows the measured time of the last submit,
//! aiming at [`SubmitPacing::target`]. The trajectory does not depend on it: a submit boundary
//! changes no arithmetic (tests/gpu_pacing.rs checks this bit for bit).

use std::time::Duration;

/// The submit length the engine aims at by default: long enough that the submit and the
/// status read-back (a few hundred microseconds on lavapipe) cost under 1% of the work, an
/// eighth of Windows' 2 s TDR limit.
pub const DEFAULT_TARGET: Duration = Duration::from_millis(250);

/// The first submit's length, when nothing is measured yet: one step, since a step of a
/// million ellipsoids on a software adapter takes tens of seconds (the growth to 256 steps
/// costs four more submits where steps are fast).
pub const FIRST_STEPS: u32 = 1;

/// A measured submit can at most quadruple the next one, so that one fast submit (a step
/// without a list build, say) cannot make the next overshoot the target many times.
const MAX_GROWTH: u32 = 4;

/// The steps of the next submit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubmitPacing {
    /// The most steps one submit holds (the per-step uniform's capacity).
    pub max_steps: u32,
    /// `None`: every submit holds `max_steps`.
    pub target: Option<Duration>,
    next: u32,
}

impl SubmitPacing {
    pub fn new(max_steps: u32, target: Option<Duration>) -> Self {
        let max_steps = max_steps.max(1);
        let next = match target {
            Some(_) => FIRST_STEPS.min(max_steps),
            None => max_steps,
        };
        Self {
            max_steps,
            target,
            next,
        }
    }

    /// Steps of the next submit.
    pub fn next_steps(&self) -> u32 {
        self.next
    }

    /// Takes the wall time of a submit of `steps` steps (recording, execution and read-back)
    /// into the next count: `steps x target / elapsed`, at most `MAX_GROWTH` times `steps`,
    /// between 1 and `max_steps`.
    pub fn record(&mut self, steps: u32, elapsed: Duration) {
        let Some(target) = self.target else { return };
        let per_step = elapsed.as_secs_f64() / steps.max(1) as f64;
        let wanted = if per_step > 0.0 {
            (target.as_secs_f64() / per_step).floor()
        } else {
            f64::INFINITY
        };
        let ceiling = steps.saturating_mul(MAX_GROWTH).min(self.max_steps);
        self.next = (wanted.min(ceiling as f64) as u32).max(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn fixed_pacing_always_gives_the_maximum() {
        let mut p = SubmitPacing::new(256, None);
        assert_eq!(p.next_steps(), 256);
        p.record(256, Duration::from_secs(30));
        assert_eq!(p.next_steps(), 256);
    }

    #[test]
    fn paced_submits_approach_the_target_without_overshooting() {
        let mut p = SubmitPacing::new(256, Some(ms(250)));
        assert_eq!(p.next_steps(), FIRST_STEPS);
        // 10 ms a step: 25 steps reach the target, reached after a growth of at most 4x.
        p.record(1, ms(10));
        assert_eq!(p.next_steps(), 4);
        p.record(4, ms(40));
        assert_eq!(p.next_steps(), 16);
        p.record(16, ms(160));
        assert_eq!(p.next_steps(), 25);
        p.record(25, ms(250));
        assert_eq!(p.next_steps(), 25);
        // The scene got 10x slower (a build, more contacts): the next submit shrinks at once.
        p.record(25, ms(2500));
        assert_eq!(p.next_steps(), 2);
        // A step slower than the target alone still runs, one per submit.
        p.record(2, ms(1000));
        assert_eq!(p.next_steps(), 1);
    }

    #[test]
    fn fast_submits_are_capped_at_the_maximum() {
        let mut p = SubmitPacing::new(256, Some(ms(250)));
        for _ in 0..6 {
            let n = p.next_steps();
            p.record(n, Duration::ZERO);
        }
        assert_eq!(p.next_steps(), 256);
        let mut q = SubmitPacing::new(0, Some(ms(250)));
        assert_eq!(q.next_steps(), 1);
        q.record(1, Duration::ZERO);
        assert_eq!(q.next_steps(), 1);
    }
}
