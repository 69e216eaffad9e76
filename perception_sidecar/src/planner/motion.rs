//! Reading a demonstration's motion without annotation: when the hand rests, what the gripper
//! does (a closing on something is a pick, an opening of a held thing a place), where the hand
//! touches down without the gripper (an approach–dwell–retreat is a press, one that slides a
//! wipe), and around each interaction the subtask's phases — the alignment ends where the
//! final approach to the interaction begins, the subtask where the retreat from it comes to
//! rest (the paper's decomposition prompt: a short pullback, a long next alignment).

use nalgebra::{Point3, Vector3};
use osil_shared::demo::DemoSample;
use serde::{Deserialize, Serialize};

/// Thresholds of the motion reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionParams {
    /// Half-width of the window speeds are measured over (s): long enough to average out a
    /// hand's tremor.
    pub window_s: f64,
    /// Below this speed the hand rests (m/s; turning counts `turn_m_per_rad` metres a radian).
    pub rest_speed_m_s: f64,
    /// Above this speed the hand moves (m/s).
    pub move_speed_m_s: f64,
    /// Metres a radian of turning counts as, in the speed.
    pub turn_m_per_rad: f64,
    /// A change of the gripper width smaller than this is not an event (m).
    pub width_event_m: f64,
    /// A gripper that closes to less than this holds nothing (m).
    pub empty_width_m: f64,
    /// A contact made without the gripper is a dip at least this deep on both sides (m): a
    /// hover lowered and raised again by a few centimetres, as a hand settles over its target,
    /// is not one.
    pub contact_rise_m: f64,
    /// The contact lasts while the hand stays within this of its lowest point (m).
    pub contact_band_m: f64,
    /// A contact that slides further than this is a wipe, not a press (m).
    pub press_slide_m: f64,
    /// The final approach stays within the interaction's footprint widened by this (m): a
    /// hover up to 2.5 cm off the target's centre, over a grasp up to 1.2 cm along it.
    pub footprint_margin_m: f64,
    /// A hover over the target is at least this far above where the interaction happens (m).
    pub hover_above_m: f64,
    /// A rest broken for no longer than this (a hand's jitter) is one rest (s).
    pub rest_gap_s: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            window_s: 0.1,
            rest_speed_m_s: 0.03,
            move_speed_m_s: 0.05,
            turn_m_per_rad: 0.05,
            width_event_m: 0.005,
            empty_width_m: 0.003,
            contact_rise_m: 0.04,
            contact_band_m: 0.005,
            press_slide_m: 0.02,
            footprint_margin_m: 0.04,
            hover_above_m: 0.03,
            rest_gap_s: 0.2,
        }
    }
}

/// What the hand does to its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InteractionKind {
    /// The gripper closed on something.
    Pick,
    /// The gripper let go of what it held.
    Place,
    /// The hand dipped onto something and came back without sliding.
    Press,
    /// The hand dipped onto something and slid over it.
    Wipe,
}

impl InteractionKind {
    /// The verb a subtask's name starts with.
    pub fn verb(self) -> &'static str {
        match self {
            InteractionKind::Pick => "pick",
            InteractionKind::Place => "place on",
            InteractionKind::Press => "press",
            InteractionKind::Wipe => "wipe",
        }
    }
}

/// One interaction found in the demonstration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Interaction {
    /// What it is.
    pub kind: InteractionKind,
    /// First and last frame of the interaction itself (the gripper moving, or the contact).
    pub frames: [usize; 2],
    /// Where the TCP was during it (robot base frame, m): the object is there.
    pub point: [f64; 3],
    /// Gripper width before and after (m).
    pub widths_m: [f64; 2],
}

/// A subtask's phases, as frame indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Phases {
    /// First frame (the alignment starts here).
    pub start: usize,
    /// First frame of the execution phase (the final approach).
    pub execute: usize,
    /// Last frame (the retreat has come to rest).
    pub end: usize,
}

/// The motion signals of a demonstration.
pub struct MotionReading<'a> {
    samples: &'a [DemoSample],
    params: MotionParams,
    /// Per frame, the hand's speed over the window (m/s, turning included).
    pub speed: Vec<f64>,
}

impl<'a> MotionReading<'a> {
    /// Measures the speeds of `samples` (at least two).
    pub fn new(samples: &'a [DemoSample], params: MotionParams) -> Self {
        let n = samples.len();
        let speed = (0..n)
            .map(|i| {
                let (mut a, mut b) = (i, i);
                while a > 0 && samples[i].t_s - samples[a - 1].t_s <= params.window_s {
                    a -= 1;
                }
                while b + 1 < n && samples[b + 1].t_s - samples[i].t_s <= params.window_s {
                    b += 1;
                }
                let dt = samples[b].t_s - samples[a].t_s;
                if b == a || dt <= 0.0 {
                    return 0.0;
                }
                let (pa, pb) = (&samples[a].pose, &samples[b].pose);
                let shift = (pb.translation.vector - pa.translation.vector).norm();
                let turn = pa.rotation.angle_to(&pb.rotation);
                (shift + params.turn_m_per_rad * turn) / dt
            })
            .collect();
        Self {
            samples,
            params,
            speed,
        }
    }

    fn position(&self, i: usize) -> Vector3<f64> {
        self.samples[i].pose.translation.vector
    }

    fn width(&self, i: usize) -> f64 {
        self.samples[i].gripper_width_m
    }

    fn rests(&self, i: usize) -> bool {
        self.speed[i] < self.params.rest_speed_m_s
    }

    /// Whether the hand is at least [`MotionParams::hover_above_m`] above `it` at frame `i`.
    fn above(&self, it: &Interaction, i: usize) -> bool {
        self.position(i).z >= it.point[2] + self.params.hover_above_m
    }

    /// The runs of frames in which the gripper width changes, with the width before and after.
    fn gripper_runs(&self) -> Vec<([usize; 2], [f64; 2])> {
        let n = self.samples.len();
        let changing = |i: usize| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            (self.width(b) - self.width(a)).abs() > 1e-4
        };
        let mut runs = Vec::new();
        let mut i = 0;
        while i < n {
            if !changing(i) {
                i += 1;
                continue;
            }
            let first = i;
            while i + 1 < n && changing(i + 1) {
                i += 1;
            }
            let before = self.width(first.saturating_sub(1));
            let after = self.width((i + 1).min(n - 1));
            if (after - before).abs() >= self.params.width_event_m {
                runs.push(([first, i], [before, after]));
            }
            i += 1;
        }
        runs
    }

    /// The interactions in time order: gripper events first, then the contacts made between
    /// them without the gripper.
    pub fn interactions(&self) -> Vec<Interaction> {
        let mut found = Vec::new();
        let mut holding = false;
        for (frames, widths) in self.gripper_runs() {
            let kind = if widths[1] < widths[0] {
                // Closing on nothing (readying the fingers for a press) is not a pick.
                if widths[1] < self.params.empty_width_m {
                    continue;
                }
                holding = true;
                InteractionKind::Pick
            } else if holding {
                holding = false;
                InteractionKind::Place
            } else {
                continue;
            };
            found.push(Interaction {
                kind,
                frames,
                point: self.position(frames[0]).into(),
                widths_m: widths,
            });
        }
        // Contacts lie in the stretches between gripper events.
        let mut bounds = vec![0usize];
        for g in &found {
            bounds.push(g.frames[0]);
            bounds.push(g.frames[1] + 1);
        }
        bounds.push(self.samples.len());
        let stretches: Vec<(usize, usize)> = bounds
            .chunks(2)
            .map(|c| (c[0], c[1]))
            .filter(|(a, b)| b > a)
            .collect();
        for (a, b) in stretches {
            found.extend(self.contacts(a, b));
        }
        found.sort_by_key(|i| i.frames[0]);
        found
    }

    /// The dips of the hand in frames `a..b`: a lowest point with a rise of at least
    /// `contact_rise_m` on both sides within the stretch.
    fn contacts(&self, a: usize, b: usize) -> Vec<Interaction> {
        let z = |i: usize| self.position(i).z;
        let mut found = Vec::new();
        let mut pending = vec![(a, b)];
        while let Some((a, b)) = pending.pop() {
            if b <= a + 2 {
                continue;
            }
            let lowest = (a..b).min_by(|&i, &j| z(i).total_cmp(&z(j))).unwrap_or(a);
            let rise = |range: std::ops::Range<usize>| {
                range.map(z).fold(f64::NEG_INFINITY, f64::max) - z(lowest)
            };
            let dip = rise(a..lowest + 1).min(rise(lowest..b));
            if dip < self.params.contact_rise_m {
                pending.push((a, lowest));
                pending.push((lowest + 1, b));
                continue;
            }
            let band = z(lowest) + self.params.contact_band_m;
            let mut first = lowest;
            while first > a && z(first - 1) <= band {
                first -= 1;
            }
            let mut last = lowest;
            while last + 1 < b && z(last + 1) <= band {
                last += 1;
            }
            let points: Vec<Vector3<f64>> = (first..=last).map(|i| self.position(i)).collect();
            let centre = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
            let slide = points
                .iter()
                .map(|p| (p.xy() - centre.xy()).norm())
                .fold(0.0, f64::max);
            found.push(Interaction {
                kind: if slide > self.params.press_slide_m {
                    InteractionKind::Wipe
                } else {
                    InteractionKind::Press
                },
                frames: [first, last],
                point: Point3::from(centre).into(),
                widths_m: [self.width(first), self.width(last)],
            });
            pending.push((a, first));
            pending.push((last + 1, b));
        }
        found
    }

    /// The phases of each interaction's subtask: the alignment from the previous subtask's end
    /// to the final approach, the execution from there to where the retreat comes to rest.
    pub fn phases(&self, interactions: &[Interaction]) -> Vec<Phases> {
        let n = self.samples.len();
        let mut phases = Vec::with_capacity(interactions.len());
        let mut start = 0usize;
        for it in interactions {
            let [c0, c1] = it.frames;
            let footprint = self.footprint(it);
            let execute = self
                .final_approach(it, &footprint, start)
                .max(start + 1)
                .min(c0);
            // The retreat: up to the first rest, at least hover_above_m above the
            // interaction, after the hand has moved away again (a hesitation as the load comes
            // onto the arm a centimetre into a lift is not the end), or to where it leaves the
            // footprint (a lift that flows into the carry never rests).
            let moving = (c1 + 1..n).find(|&i| self.speed[i] >= self.params.move_speed_m_s);
            let done = |i: usize| self.rests(i) && self.above(it, i);
            let end = moving
                .and_then(|m| (m..n).find(|&i| done(i) || !footprint.holds(&self.position(i))))
                .map_or(n - 1, |i| if done(i) { i } else { i - 1 });
            phases.push(Phases {
                start,
                execute,
                end,
            });
            start = end + 1;
        }
        phases
    }

    /// Where the final approach to `it` begins: after the longest rest inside the
    /// interaction's `footprint` (not one the phase begins with), at least
    /// [`MotionParams::hover_above_m`] above it (the hand
    /// holding still over its target before it commits; a side approach or a wipe's move to
    /// its first stroke may pause there too, but briefly), on the path that stays in the
    /// footprint up to the interaction; where the hand never rests there, after the moment it
    /// moved slowest over the target; where it was never above it either, where the path
    /// entered the footprint.
    fn final_approach(&self, it: &Interaction, footprint: &Footprint, start: usize) -> usize {
        let c0 = it.frames[0];
        let mut enter = c0;
        while enter > start && footprint.holds(&self.position(enter - 1)) {
            enter -= 1;
        }
        // The rest at the interaction itself (the hand still while the fingers start to close)
        // is part of the execution, not a hover.
        let hovering = |i: usize| self.above(it, i);
        let resting = |i: usize| self.rests(i) && hovering(i);
        let t = |i: usize| self.samples[i].t_s;
        // The rests as [first, last] frames, across the moments a hand's jitter broke one for.
        let mut rests: Vec<[usize; 2]> = Vec::new();
        for i in (enter..c0).filter(|&i| resting(i)) {
            match rests.last_mut() {
                Some(rest) if t(i) - t(rest[1]) <= self.params.rest_gap_s => rest[1] = i,
                _ => rests.push([i, i]),
            }
        }
        // A rest the phase begins with (the overview, or where the last subtask left the hand)
        // is where the hand came from, not a hover over this target.
        if let Some([_, last]) = rests
            .iter()
            .filter(|rest| rest[0] > start)
            .max_by(|a, b| (t(a[1]) - t(a[0])).total_cmp(&(t(b[1]) - t(b[0]))))
        {
            return last + 1;
        }
        (enter..c0)
            .filter(|&i| hovering(i))
            .min_by(|&i, &j| self.speed[i].total_cmp(&self.speed[j]))
            .map_or(enter, |i| i + 1)
    }
}

/// Where in the horizontal plane an interaction happens: the box of the hand's positions
/// during it, widened by a margin.
struct Footprint {
    lo: nalgebra::Vector2<f64>,
    hi: nalgebra::Vector2<f64>,
}

impl Footprint {
    /// Whether `p` lies over the footprint.
    fn holds(&self, p: &Vector3<f64>) -> bool {
        (0..2).all(|k| p[k] >= self.lo[k] && p[k] <= self.hi[k])
    }
}

impl MotionReading<'_> {
    /// The footprint of `it`.
    fn footprint(&self, it: &Interaction) -> Footprint {
        let [c0, c1] = it.frames;
        let margin = nalgebra::Vector2::repeat(self.params.footprint_margin_m);
        let first = self.position(c0).xy();
        let (lo, hi) = (c0..=c1).fold((first, first), |(lo, hi), i| {
            let p = self.position(i).xy();
            (lo.inf(&p), hi.sup(&p))
        });
        Footprint {
            lo: lo - margin,
            hi: hi + margin,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    /// A demo at 30 fps through `(position, width, seconds to get there)` legs, with
    /// minimum-jerk motion on each leg.
    fn demo(legs: &[([f64; 3], f64, f64)]) -> Vec<DemoSample> {
        let mut samples = Vec::new();
        let mut from = (Vector3::from(legs[0].0), legs[0].1);
        let mut t = 0.0;
        for &(to, width, duration) in legs {
            let to = (Vector3::from(to), width);
            let steps = (duration * 30.0).round().max(1.0) as usize;
            for k in 1..=steps {
                let tau = k as f64 / steps as f64;
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                samples.push(DemoSample {
                    index: samples.len() as u64,
                    t_s: t,
                    pose: Isometry3::from_parts(
                        Translation3::from(from.0 + (to.0 - from.0) * s),
                        UnitQuaternion::identity(),
                    ),
                    gripper_width_m: from.1 + (to.1 - from.1) * s,
                });
                t += 1.0 / 30.0;
            }
            from = to;
        }
        samples
    }

    #[test]
    fn a_pick_and_place_reads_as_two_subtasks_split_at_the_hover() {
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.2, 0.1, 0.15], 0.08, 2.0),  // align: over the block
            ([0.2, 0.1, 0.03], 0.08, 1.0),  // final approach
            ([0.2, 0.1, 0.03], 0.05, 1.0),  // grasp
            ([0.2, 0.1, 0.15], 0.05, 1.0),  // lift
            ([-0.1, 0.2, 0.15], 0.05, 2.0), // carry: align over the place
            ([-0.1, 0.2, 0.08], 0.05, 1.0), // lower
            ([-0.1, 0.2, 0.08], 0.08, 1.0), // release
            ([-0.1, 0.2, 0.15], 0.08, 1.0), // retreat
        ]);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        let kinds: Vec<_> = found.iter().map(|i| i.kind).collect();
        assert_eq!(kinds, [InteractionKind::Pick, InteractionKind::Place]);
        assert!((found[0].point[2] - 0.03).abs() < 1e-3);
        let phases = reading.phases(&found);
        // Legs end at frames 14, 74, 104, 134, 164, 224, 254, 284, 314.
        assert!((75..=85).contains(&phases[0].execute), "{phases:?}");
        assert!((155..=170).contains(&phases[0].end), "{phases:?}");
        assert_eq!(phases[1].start, phases[0].end + 1);
        assert!((225..=235).contains(&phases[1].execute), "{phases:?}");
    }

    #[test]
    fn a_hesitation_early_in_the_lift_does_not_end_the_pick() {
        // The hand stops for 0.3 s 1.5 cm into the lift (the load coming onto the arm), then
        // lifts on and rests 12 cm up.
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.2, 0.1, 0.15], 0.08, 2.0),
            ([0.2, 0.1, 0.03], 0.08, 1.0),
            ([0.2, 0.1, 0.03], 0.05, 1.0),
            ([0.2, 0.1, 0.045], 0.05, 0.4),
            ([0.2, 0.1, 0.045], 0.05, 0.3),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
        ]);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        // Legs end at frames 14, 74, 104, 134, 146, 155, 185, 215.
        let end = reading.phases(&found)[0].end;
        assert!((175..=190).contains(&end), "the pick ends at frame {end}");
    }

    /// The frame the one interaction in a demonstration of `legs` is executed from.
    fn execution_start(legs: &[([f64; 3], f64, f64)]) -> usize {
        let s = demo(legs);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        reading.phases(&found)[0].execute
    }

    #[test]
    fn a_hover_3_cm_beside_the_grasp_is_still_the_hover() {
        // The hand holds still 3 cm off the object's side of the grasp, then comes down
        // sideways onto it: a person hovers over the object, not over the exact grasp point.
        // Legs end at frames 14, 74, 104, 134, 164, 194, 224: the hover is 74–104.
        let execute = execution_start(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.2, 0.13, 0.15], 0.08, 2.0),
            ([0.2, 0.13, 0.15], 0.08, 1.0),
            ([0.2, 0.1, 0.03], 0.08, 1.0),
            ([0.2, 0.1, 0.03], 0.05, 1.0),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
        ]);
        assert!(
            (100..=110).contains(&execute),
            "execution from frame {execute}"
        );
    }

    #[test]
    fn the_rest_a_phase_begins_with_is_not_its_hover() {
        // The hand starts at rest right above the object for 1 s, comes down to hover for
        // 0.5 s, then takes it: the longer rest it started from is where it came from.
        // Legs end at frames 29, 59, 74, 104, …: the hover is 59–74.
        let execute = execution_start(&[
            ([0.2, 0.1, 0.4], 0.08, 1.0),
            ([0.2, 0.1, 0.15], 0.08, 1.0),
            ([0.2, 0.1, 0.15], 0.08, 0.5),
            ([0.2, 0.1, 0.03], 0.08, 1.0),
            ([0.2, 0.1, 0.03], 0.05, 1.0),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
            ([0.2, 0.1, 0.15], 0.05, 1.0),
        ]);
        assert!(
            (70..=80).contains(&execute),
            "execution from frame {execute}"
        );
    }

    #[test]
    fn closing_on_nothing_is_not_a_pick_and_a_dip_is_a_press() {
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.1, 0.0, 0.1], 0.0, 2.0),
            ([0.1, 0.0, 0.05], 0.0, 1.0),
            ([0.1, 0.0, 0.1], 0.0, 1.0),
        ]);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].kind, InteractionKind::Press);
        let phases = reading.phases(&found);
        assert!((75..=85).contains(&phases[0].execute), "{phases:?}");
        // The retreat ends where the hand comes to rest, near the demo's end.
        assert!(
            (s.len() - 10..s.len()).contains(&phases[0].end),
            "{phases:?}"
        );
    }

    #[test]
    fn a_hover_lowered_and_raised_again_is_not_a_press() {
        // Over the button from the side, 3 cm low, a rest, up onto the hover, then the press.
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.0, 0.5),
            ([0.18, 0.0, 0.12], 0.0, 2.0),
            ([0.18, 0.0, 0.12], 0.0, 0.4),
            ([0.1, 0.0, 0.15], 0.0, 1.0),
            ([0.1, 0.0, 0.05], 0.0, 1.0),
            ([0.1, 0.0, 0.15], 0.0, 1.0),
        ]);
        let found = MotionReading::new(&s, MotionParams::default()).interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].kind, InteractionKind::Press);
        assert!((found[0].point[2] - 0.05).abs() < 0.005, "{found:?}");
    }

    #[test]
    fn a_hand_that_never_rests_over_its_target_begins_its_final_approach_where_it_slowed() {
        // Straight on from the approach into the descent, still at the grasp, then the closing.
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.1, 0.0, 0.15], 0.08, 0.6),
            ([0.1, 0.0, 0.05], 0.08, 0.5),
            ([0.1, 0.0, 0.05], 0.08, 0.6),
            ([0.1, 0.0, 0.05], 0.03, 0.9),
            ([0.1, 0.0, 0.15], 0.03, 1.0),
        ]);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        let hover = 15 + 18;
        let execute = reading.phases(&found)[0].execute;
        assert!(
            (hover - 3..=hover + 3).contains(&execute),
            "the execution starts at frame {execute}, the hover is at {hover}"
        );
    }

    #[test]
    fn a_hover_a_jitter_broke_is_one_rest() {
        // At rest over the target, a 1.5 cm twitch and back, at rest again, then the grasp.
        let s = demo(&[
            ([0.0, 0.0, 0.4], 0.08, 0.5),
            ([0.1, 0.0, 0.15], 0.08, 1.5),
            ([0.1, 0.0, 0.15], 0.08, 0.5),
            ([0.1, 0.015, 0.15], 0.08, 0.1),
            ([0.1, 0.0, 0.15], 0.08, 0.1),
            ([0.1, 0.0, 0.15], 0.08, 0.5),
            ([0.1, 0.0, 0.05], 0.08, 1.0),
            ([0.1, 0.0, 0.05], 0.03, 0.9),
            ([0.1, 0.0, 0.15], 0.03, 1.0),
        ]);
        let reading = MotionReading::new(&s, MotionParams::default());
        let found = reading.interactions();
        assert_eq!(found.len(), 1, "{found:?}");
        let descent = 15 + 45 + 15 + 3 + 3 + 15;
        let execute = reading.phases(&found)[0].execute;
        assert!(
            (descent - 4..=descent + 4).contains(&execute),
            "the execution starts at frame {execute}, the descent at {descent}"
        );
    }
}
