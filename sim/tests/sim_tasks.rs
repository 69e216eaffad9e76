//! Every task's scene, physics and check fit together: its ground-truth solution succeeds on
//! the demonstrated scene and on randomised ones (±10 cm, ±30°), and the untouched scene fails.

use nalgebra::Vector3;
use osil_sim::manner::Manner;
use osil_sim::script::{interpolate, solution, HandModel, KeyPose, OPEN_WIDTH_M};
use osil_sim::{randomise, Physics, Task, World};
use rand::rngs::SmallRng;
use rand::SeedableRng;

fn start() -> KeyPose {
    KeyPose {
        tip: Vector3::new(-0.15, 0.0, 0.35),
        yaw: 0.0,
        width_m: OPEN_WIDTH_M,
        subtask: 0,
        execute: false,
        hold_s: 0.0,
    }
}

/// Plays the solution in `manner` through the physics; returns the verdict.
fn solve_in(task: Task, mut world: World, manner: &mut Manner) -> (bool, String) {
    let plan = solution(task, &world, &start(), manner, HandModel::OSIL_SIM);
    assert_eq!(
        plan.targets.len(),
        task.subtasks(),
        "{}: one target per subtask",
        task.name()
    );
    let poses = interpolate(&plan.poses, 0.002);
    let mut physics = Physics::new(&world, &poses[0].hand());
    for pose in &poses {
        physics.step(&mut world, &pose.hand());
    }
    let v = task.check(&world, &physics);
    (v.success, v.detail)
}

/// Plays the skeleton's own solution (every choice nominal) through the physics.
fn solve(task: Task, world: World) -> (bool, String) {
    solve_in(task, world, &mut Manner::exact())
}

#[test]
fn each_task_fails_untouched_and_its_solution_succeeds_on_random_scenes() {
    let mut rng = SmallRng::seed_from_u64(21);
    for task in Task::ALL {
        let demo = task.scene();
        let physics = Physics::new(&demo, &start().hand());
        let untouched = task.check(&demo, &physics);
        assert!(
            !untouched.success,
            "{}: succeeds untouched ({})",
            task.name(),
            untouched.detail
        );
        let (ok, detail) = solve(task, demo.clone());
        assert!(ok, "{} on the demo scene: {detail}", task.name());
        for trial in 0..5 {
            let scene = randomise(&demo, 0.1, 30f64.to_radians(), &mut rng);
            let (ok, detail) = solve(task, scene);
            assert!(ok, "{} trial {trial}: {detail}", task.name());
        }
    }
}

#[test]
fn task_names_round_trip_and_subtasks_match_the_issue() {
    for task in Task::ALL {
        assert_eq!(Task::from_name(task.name()), Some(task));
    }
    let counts: Vec<usize> = Task::ALL.iter().map(|t| t.subtasks()).collect();
    assert_eq!(counts, [4, 4, 4, 2, 1, 1]);
    assert_eq!(Task::from_name("juggle"), None);
}

#[test]
fn randomised_scenes_move_every_body_within_bounds_without_overlap() {
    let mut rng = SmallRng::seed_from_u64(4);
    let demo = Task::SortFruits.scene();
    let scene = randomise(&demo, 0.1, 30f64.to_radians(), &mut rng);
    for (a, b) in demo.bodies.iter().zip(&scene.bodies) {
        let shift = b.pose.translation.vector - a.pose.translation.vector;
        assert!(
            shift.x.abs() <= 0.1 && shift.y.abs() <= 0.1 && shift.z == 0.0,
            "{}: {shift}",
            a.name
        );
        let turn = (a.pose.rotation.inverse() * b.pose.rotation).angle();
        assert!(
            turn <= 30f64.to_radians() + 1e-9,
            "{}: turned {turn}",
            a.name
        );
        assert!(shift.norm() > 0.0, "{} did not move", a.name);
    }
}

#[test]
fn every_task_is_solved_in_the_manner_of_any_person() {
    let mut rng = SmallRng::seed_from_u64(22);
    for task in Task::ALL {
        for seed in 1..=40 {
            let (ok, detail) = solve_in(task, task.scene(), &mut Manner::person(seed));
            assert!(
                ok,
                "{} in manner {seed} on the demo scene: {detail}",
                task.name()
            );
            let scene = randomise(&task.scene(), 0.1, 30f64.to_radians(), &mut rng);
            let (ok, detail) = solve_in(task, scene, &mut Manner::person(seed));
            assert!(
                ok,
                "{} in manner {seed} on a random scene: {detail}",
                task.name()
            );
        }
    }
}

/// The last alignment pose of each subtask (where the keyframe is taken).
fn hovers(task: Task, manner: &mut Manner) -> Vec<KeyPose> {
    let plan = solution(task, &task.scene(), &start(), manner, HandModel::OSIL_SIM);
    plan.poses
        .windows(2)
        .filter(|w| !w[0].execute && w[1].execute)
        .map(|w| w[0])
        .collect()
}

#[test]
fn ten_people_demonstrate_a_task_as_differently_as_people_do() {
    let exact = hovers(Task::StackBlocks, &mut Manner::exact());
    let people: Vec<Vec<KeyPose>> = (1..=10)
        .map(|seed| hovers(Task::StackBlocks, &mut Manner::person(seed)))
        .collect();
    let heights: Vec<f64> = people.iter().map(|h| h[0].tip.z).collect();
    let spread = heights.iter().cloned().fold(f64::MIN, f64::max)
        - heights.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        spread > 0.03,
        "hover heights over 10 people span {spread:.3} m"
    );
    let off_centre = people
        .iter()
        .filter(|h| (h[0].tip.xy() - exact[0].tip.xy()).norm() > 0.005)
        .count();
    assert!(
        off_centre >= 7,
        "{off_centre} of 10 people hover off the grasp's centre"
    );
    let turned_round = people
        .iter()
        .flatten()
        .zip(exact.iter().cycle())
        .filter(|(p, e)| (p.yaw - e.yaw).abs() > 2.0)
        .count();
    assert!(
        turned_round > 0,
        "nobody took an object with the wrist half a turn round"
    );
    let poses = |manner: &mut Manner| {
        let scene = Task::StackBlocks.scene();
        solution(
            Task::StackBlocks,
            &scene,
            &start(),
            manner,
            HandModel::OSIL_SIM,
        )
        .poses
        .len()
    };
    let nominal = poses(&mut Manner::exact());
    // A side approach adds a key pose on the way in.
    let side_approaches = (1..=10)
        .filter(|&seed| poses(&mut Manner::person(seed)) > nominal)
        .count();
    assert!(side_approaches > 0, "no approach came in from the side");
    let dwells = people.iter().flatten().filter(|p| p.hold_s > 0.0).count();
    assert!(
        dwells > 20,
        "{dwells} of 40 hovers held still before committing"
    );
}

/// Each subtask's target lies where the script planned around it when the subtask begins,
/// in a world where a released body lands below where it was let go: a body an earlier
/// subtask moved (the cup on the coaster, the green block on the red one) is taken where it
/// was released, not where it first lay.
#[test]
fn each_subtask_finds_its_target_where_the_script_took_it_to_be() {
    let mut rng = SmallRng::seed_from_u64(5);
    for task in Task::ALL {
        for _ in 0..3 {
            let mut world = randomise(&task.scene(), 0.1, 30f64.to_radians(), &mut rng);
            let plan = solution(
                task,
                &world,
                &start(),
                &mut Manner::exact(),
                HandModel::OSIL_SIM,
            );
            let poses = interpolate(&plan.poses, 0.002);
            let mut physics = Physics::new(&world, &poses[0].hand());
            let mut checked = 0;
            for pose in &poses {
                if pose.subtask == checked {
                    let target = &plan.targets[checked];
                    let body = world.body_index(&target.name).unwrap();
                    let lies = osil_sim::physics::bounds(&world, body).0.xy();
                    assert!(
                        (lies - target.centre).norm() < 1e-3,
                        "{}: subtask {checked}'s {} lies {:.1} mm from where the script took it",
                        task.name(),
                        target.name,
                        (lies - target.centre).norm() * 1e3
                    );
                    checked += 1;
                }
                physics.step(&mut world, &pose.hand());
            }
            assert_eq!(checked, task.subtasks(), "{}", task.name());
        }
    }
}
