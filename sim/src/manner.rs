//! How a person performs a task this time: the choices that differ from one demonstration to
//! the next while the task stays solved — how high they hover before an approach, how far off
//! the target's centre they stop, which way round they turn the wrist and how much of the turn
//! they leave for the final approach, where on an object they grasp, whether the approach
//! comes in from the side with the target partly out of view, how fast they move and how long
//! they hold still before committing.
//!
//! [`Manner::exact`] is the skeleton's own (every choice at its nominal value, no randomness):
//! what the scene tests solve with. [`Manner::person`] draws every choice from a seed within
//! the range a person shows over ten tries, each range chosen so the grasp, the place and the
//! wipe still work (a person whose grasp had failed would have tried again).

use nalgebra::{Vector2, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Nominal height of the hover above an object, where an alignment ends (m).
pub const NOMINAL_CLEARANCE_M: f64 = 0.12;
/// A person hovers this much lower or higher (m).
const CLEARANCE_SPREAD_M: f64 = 0.035;
/// … but no lower than this above an object's reach from its centre (m): lower, a long
/// object's ends leave the wrist camera's view.
const IN_VIEW_MARGIN_M: f64 = 0.035;
/// … stops up to this far off the centre, horizontally (m).
const HOVER_OFFSET_M: f64 = 0.025;
/// … leaves up to this much of the wrist's turn for the final approach (rad, either way).
const LATE_TURN_RAD: f64 = 0.26;
/// … grasps up to this far from the middle along the object's length (m), …
const GRASP_ALONG_M: f64 = 0.012;
/// … and off its middle across the fingers (m; the physics centres nothing).
const GRASP_ACROSS_M: f64 = 0.003;
/// … up to this fraction of the object's half-height above or below its middle.
const GRASP_DEPTH_FRACTION: f64 = 0.3;
/// How often a person takes an object with the wrist half a turn round from the nearer way.
const FAR_GRASP_CHANCE: f64 = 0.25;
/// How often an approach comes in from the side, the target at the image border until the
/// hand slides over it.
const SIDE_APPROACH_CHANCE: f64 = 0.35;
/// How far to the side such an approach comes in from (m).
const SIDE_APPROACH_M: std::ops::Range<f64> = 0.06..0.10;
/// A person's pace against the nominal one.
const TEMPO: std::ops::Range<f64> = 0.7..1.35;
/// How long a person holds still over the target before committing (s).
const DWELL_S: std::ops::Range<f64> = 0.0..0.9;

/// One demonstration's choices (see the module's documentation).
#[derive(Debug, Clone)]
pub struct Manner {
    rng: Option<SmallRng>,
    tempo: f64,
}

impl Manner {
    /// Every choice nominal: hover straight above at [`NOMINAL_CLEARANCE_M`], the wrist turned
    /// before the approach, the grasp in the middle, the nominal pace, no dwell.
    pub fn exact() -> Self {
        Self {
            rng: None,
            tempo: 1.0,
        }
    }

    /// A person's choices, drawn from `seed`.
    pub fn person(seed: u64) -> Self {
        // Kept apart from the teacher's own stream (speeds, pauses, tremor) of the same seed.
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x6d61_6e6e_6572);
        let tempo = rng.random_range(TEMPO);
        Self {
            rng: Some(rng),
            tempo,
        }
    }

    /// The pace against the nominal one (1: nominal).
    pub fn tempo(&self) -> f64 {
        self.tempo
    }

    fn draw(&mut self, range: std::ops::Range<f64>, nominal: f64) -> f64 {
        match &mut self.rng {
            Some(rng) => rng.random_range(range),
            None => nominal,
        }
    }

    /// Height of the next hover above the top of an object `radius_m` across (horizontally,
    /// from its centre; m): a person who was told to keep the target in view hovers higher
    /// over a long one.
    pub fn clearance(&mut self, radius_m: f64) -> f64 {
        let high = NOMINAL_CLEARANCE_M + CLEARANCE_SPREAD_M;
        let low = (NOMINAL_CLEARANCE_M - CLEARANCE_SPREAD_M).max(radius_m + IN_VIEW_MARGIN_M);
        if low >= high {
            // An object too wide for the range: a person hovers at its top (an empty range
            // would panic).
            return self.draw(high..high + f64::EPSILON, NOMINAL_CLEARANCE_M);
        }
        self.draw(low..high, NOMINAL_CLEARANCE_M)
    }

    /// Where the next hover stops off the target's centre, horizontally (m).
    pub fn hover_offset(&mut self) -> Vector2<f64> {
        let radius = self.draw(0.0..HOVER_OFFSET_M, 0.0);
        let angle = self.draw(0.0..std::f64::consts::TAU, 0.0);
        Vector2::new(angle.cos(), angle.sin()) * radius
    }

    /// A turn of the wrist a person adds on the way (rad): the part of a grasp's turn left
    /// for the final approach, a held object turned while it is carried.
    pub fn turn(&mut self) -> f64 {
        self.draw(-LATE_TURN_RAD..LATE_TURN_RAD, 0.0)
    }

    /// The grasp's yaw for an object lying at `body_yaw`, the hand at `hand_yaw`: the parallel
    /// fingers close the same way at `body_yaw` and half a turn from it, and a person mostly
    /// takes the nearer one (the exact manner always does) — but never one the wrist does not
    /// reach (`reaches`; a demonstration taught on the arm never passes its joint limits), so
    /// the farther one where the nearer is out of reach.
    pub fn grasp_yaw(
        &mut self,
        body_yaw: f64,
        hand_yaw: f64,
        reaches: &std::ops::RangeInclusive<f64>,
    ) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        let turn = (body_yaw - hand_yaw + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
        let near = hand_yaw + turn;
        let far = near - PI.copysign(turn);
        let habit = self.draw(0.0..1.0, 1.0) < FAR_GRASP_CHANCE;
        if (habit || !reaches.contains(&near)) && reaches.contains(&far) {
            far
        } else {
            near
        }
    }

    /// Where on an object the fingertips meet it, from its middle, in the object's own frame
    /// (x along its length, y across the fingers, z up), for an object of half-sides `half`.
    pub fn contact_offset(&mut self, half: &Vector3<f64>) -> Vector3<f64> {
        let along = (0.3 * half.x).min(GRASP_ALONG_M);
        let depth = GRASP_DEPTH_FRACTION * half.z;
        Vector3::new(
            self.draw(-along..along + f64::EPSILON, 0.0),
            self.draw(-GRASP_ACROSS_M..GRASP_ACROSS_M, 0.0),
            self.draw(-depth..depth + f64::EPSILON, 0.0),
        )
    }

    /// Where the next approach comes in from, horizontally off the hover (m): zero for an
    /// approach from above.
    pub fn side_approach(&mut self) -> Vector2<f64> {
        if self.draw(0.0..1.0, 1.0) >= SIDE_APPROACH_CHANCE {
            return Vector2::zeros();
        }
        let distance = self.draw(SIDE_APPROACH_M, 0.0);
        let angle = self.draw(0.0..std::f64::consts::TAU, 0.0);
        Vector2::new(angle.cos(), angle.sin()) * distance
    }

    /// How long the next hover is held before the final approach (s).
    pub fn dwell_s(&mut self) -> f64 {
        self.draw(DWELL_S, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn a_person_takes_the_far_grasp_sometimes_but_never_past_the_wrists_reach() {
        let anywhere = -10.0..=10.0;
        let near_only = -1.0..=1.0;
        let (mut far_taken, mut far_refused) = (0, 0);
        for seed in 0..200 {
            // The same draws with either reach: the seed decides, the reach only vetoes.
            let free = Manner::person(seed).grasp_yaw(0.3, 0.0, &anywhere);
            let bound = Manner::person(seed).grasp_yaw(0.3, 0.0, &near_only);
            assert!((bound - 0.3).abs() < 1e-12, "seed {seed}: {bound}");
            if (free - (0.3 - PI)).abs() < 1e-12 {
                far_taken += 1;
            } else {
                assert!((free - 0.3).abs() < 1e-12, "seed {seed}: {free}");
            }
            far_refused += usize::from((free - bound).abs() > 1e-12);
        }
        assert!(
            far_taken > 20,
            "the far grasp is a habit: {far_taken} of 200"
        );
        assert_eq!(far_taken, far_refused);
    }

    #[test]
    fn the_far_grasp_is_taken_where_the_near_one_is_out_of_the_wrists_reach() {
        for seed in 0..50 {
            let yaw = Manner::person(seed).grasp_yaw(0.3, 0.0, &(-3.5..=-2.0));
            assert!((yaw - (0.3 - PI)).abs() < 1e-12, "seed {seed}: {yaw}");
        }
    }
}
