//! Behaviour of the built-in tasks and their operators.

use gsr_sim::generate::{demo_seed, eval_seeds, filter_keys, generate};
use gsr_sim::tasks::pick_place::{PickPlace, PickPlaceOperator};
use gsr_sim::{Camera, Env, EvalSummary, Policy, Skill, Task, TaskKind, evaluate, rollout};

fn scores(kind: TaskKind, skill: Skill, n: usize) -> EvalSummary {
    let seeds = eval_seeds(7, n);
    EvalSummary::of(&evaluate(
        &seeds,
        || Task(kind).env(),
        || Task(kind).operator(skill),
        false,
    ))
}

#[test]
fn rollouts_are_deterministic_per_seed() {
    for kind in TaskKind::ALL {
        let run = |seed| {
            let mut env = Task(kind).env();
            let mut op = Task(kind).operator(Skill::Worse);
            rollout(&mut env, &mut op, seed, true)
        };
        let (a, b, c) = (run(11), run(11), run(12));
        assert_eq!(a, b, "{}: same seed, same episode", kind.name());
        assert_ne!(
            a.observations[0],
            c.observations[0],
            "{}: seeds randomise the start",
            kind.name()
        );
    }
}

#[test]
fn better_operators_are_quicker_and_succeed() {
    for kind in TaskKind::ALL {
        let [better, okay, worse] = Skill::ALL.map(|s| scores(kind, s, 30));
        assert!(
            better.success_rate >= 0.95,
            "{}: better SR {}",
            kind.name(),
            better.success_rate
        );
        assert!(
            okay.success_rate >= 0.9,
            "{}: okay SR {}",
            kind.name(),
            okay.success_rate
        );
        assert!(
            worse.success_rate >= 0.5,
            "{}: worse SR {}",
            kind.name(),
            worse.success_rate
        );
        let (b, o, w) = (
            better.time_to_success.unwrap(),
            okay.time_to_success.unwrap(),
            worse.time_to_success.unwrap(),
        );
        assert!(
            b * 1.3 < o && o * 1.3 < w,
            "{}: TTS {b} {o} {w} must grow with worse skill",
            kind.name()
        );
    }
}

#[test]
fn worse_operator_fails_grasps_and_retries() {
    let mut failed_then_succeeded = 0;
    let mut better_failures = 0;
    for seed in 0..20 {
        let mut env = PickPlace::new();
        let mut op = PickPlaceOperator::new(Skill::Worse);
        let ep = rollout(&mut env, &mut op, seed, true);
        if op.failed_grasps > 0 && ep.success {
            failed_then_succeeded += 1;
            // The retry is visible in the data: the box was lifted only after
            // the gripper had risen without it at least once.
            let heights: Vec<f32> = ep.observations.iter().map(|o| o.get("object")[1]).collect();
            assert!(
                heights.iter().any(|&h| h > 0.1),
                "seed {seed}: box lifted eventually"
            );
        }
        let mut env = PickPlace::new();
        let mut good = PickPlaceOperator::new(Skill::Better);
        rollout(&mut env, &mut good, seed, false);
        better_failures += good.failed_grasps;
    }
    assert!(
        failed_then_succeeded >= 5,
        "only {failed_then_succeeded} worse demos recovered from a failed grasp"
    );
    assert!(
        better_failures <= 3,
        "better operator failed {better_failures} grasps"
    );
}

/// The operators' record of their own waste: one label per action; a
/// worse demo that failed a grasp has the failed attempt labelled, its
/// pauses are pauses (the gripper stands still), the better operator
/// wastes nothing; the worse maze operator's dead end is a detour.
#[test]
fn operators_label_their_own_waste() {
    use gsr_env::StepLabel;
    use gsr_sim::tasks::maze::{Maze, MazeOperator};
    let mut recovered = 0;
    for seed in 0..20 {
        let mut env = PickPlace::new();
        let mut op = PickPlaceOperator::new(Skill::Worse);
        let ep = rollout(&mut env, &mut op, seed, true);
        let labels = ep.labels.clone().expect("operators label their steps");
        assert_eq!(labels.len(), ep.actions.len(), "seed {seed}");
        let count = |l: StepLabel| labels.iter().filter(|&&x| x == l).count();
        if op.failed_grasps > 0 && ep.success {
            recovered += 1;
            assert!(count(StepLabel::FailedAttempt) > 0, "seed {seed}");
            // The attempt that succeeded ends the demo: its steps are never
            // a failed attempt (a pause may come last, while the box settles).
            assert_ne!(labels.last(), Some(&StepLabel::FailedAttempt));
        }
        for (t, l) in labels.iter().enumerate() {
            if *l == StepLabel::Pause {
                assert_eq!(&ep.actions[t][..2], &[0.0, 0.0], "seed {seed} step {t}");
            }
        }
        let mut env = PickPlace::new();
        let mut good = PickPlaceOperator::new(Skill::Better);
        let ep = rollout(&mut env, &mut good, seed, true);
        if good.failed_grasps == 0 {
            assert!(
                ep.labels.unwrap().iter().all(|l| !l.is_waste()),
                "seed {seed}"
            );
        }
    }
    assert!(recovered >= 5, "{recovered}");
    let mut detours = 0;
    for seed in 0..10 {
        let mut env = Maze::new();
        let mut op = MazeOperator::new(Skill::Worse);
        let ep = rollout(&mut env, &mut op, seed, true);
        let labels = ep.labels.unwrap();
        detours += usize::from(labels.contains(&StepLabel::Detour));
        let mut env = Maze::new();
        let mut good = MazeOperator::new(Skill::Better);
        let ep = rollout(&mut env, &mut good, seed, true);
        assert!(ep.labels.unwrap().iter().all(|l| !l.is_waste()));
    }
    assert!(
        detours >= 8,
        "{detours} of 10 worse maze demos show their dead end"
    );
}

#[test]
fn physics_keeps_the_box_on_the_table_and_inside_the_walls() {
    for seed in 0..40 {
        for skill in Skill::ALL {
            let mut env = PickPlace::new();
            let mut op = PickPlaceOperator::new(skill);
            let ep = rollout(&mut env, &mut op, seed, true);
            for (t, o) in ep.observations.iter().enumerate() {
                let b = o.get("object");
                assert!(
                    b[1] > 0.02,
                    "seed {seed} {skill:?} step {t}: box sank to y = {}",
                    b[1]
                );
                assert!(
                    b[0].abs() < 0.58,
                    "seed {seed} {skill:?} step {t}: box left the table at x = {}",
                    b[0]
                );
                assert!(b.iter().all(|v| v.is_finite()));
            }
        }
    }
}

#[test]
fn an_untouched_box_stays_put() {
    let mut env = PickPlace::new();
    let start = env.reset(3).get("object").to_vec();
    for _ in 0..300 {
        env.step(&[0.0, 1.0, -1.0]);
    }
    let mut op = PickPlaceOperator::new(Skill::Better);
    op.reset(3);
    let obs = env.step(&[0.0, 0.0, -1.0]).obs;
    let end = obs.get("object");
    assert!(
        (end[0] - start[0]).abs() < 1e-3 && (end[1] - start[1]).abs() < 1e-3,
        "{start:?} -> {end:?}"
    );
}

#[test]
fn generation_keeps_successes_and_builds_filter_keys() {
    let ops = [(Skill::Better, 5), (Skill::Okay, 3), (Skill::Worse, 6)];
    let demos = generate(Task(TaskKind::PickPlace), &ops, 1, true).unwrap();
    let ok = demos.iter().filter(|d| d.episode.success).count();
    assert_eq!(ok, 14);
    let keys = filter_keys(&demos);
    let get = |n: &str| keys.iter().find(|k| k.0 == n).unwrap().1.clone();
    assert_eq!(get("better").len(), 5);
    assert_eq!(get("worse_better20").len(), 6 + 1);
    assert_eq!(get("worse_okay").len(), 9);
    assert_eq!(get("failed").len(), demos.len() - 14);
    assert!(get("failed").iter().all(|&i| !demos[i].episode.success));
    // Training and evaluation seeds never meet.
    let train: Vec<u64> = (0..1000).map(|i| demo_seed(0, Skill::Worse, i)).collect();
    assert!(eval_seeds(0, 1000).iter().all(|s| !train.contains(s)));
    // Deterministic.
    let again = generate(Task(TaskKind::PickPlace), &ops, 1, true).unwrap();
    assert_eq!(again.len(), demos.len());
    assert!(
        again
            .iter()
            .zip(&demos)
            .all(|(a, b)| a.episode == b.episode)
    );
}

#[test]
fn renders_are_images() {
    for kind in TaskKind::ALL {
        for camera in Camera::ALL {
            let mut env = Task(kind).env();
            env.reset(0);
            let img = env.render(camera, 32);
            assert_eq!(img.len(), 32 * 32 * 3);
            let distinct: std::collections::HashSet<&[u8]> = img.chunks(3).collect();
            assert!(
                distinct.len() >= 3,
                "{} {}: render shows the scene",
                kind.name(),
                camera.name()
            );
        }
    }
}

/// The share of pixels of colour `rgb` in a square RGB image, and the mean
/// column of those pixels (in [0, 1]).
fn colour_share_and_column(img: &[u8], size: usize, rgb: [u8; 3]) -> (f64, f64) {
    let at: Vec<usize> = (0..size * size)
        .filter(|i| img[i * 3..i * 3 + 3] == rgb)
        .collect();
    let column = at.iter().map(|i| (i % size) as f64).sum::<f64>() / at.len().max(1) as f64;
    (at.len() as f64 / (size * size) as f64, column / size as f64)
}

#[test]
fn the_eye_in_hand_camera_follows_the_gripper_close_up() {
    let fingers = [50, 50, 60];
    let mut env = Task(TaskKind::PickPlace).env();
    let start = env.reset(3).get("gripper")[0];
    let (eye, eye_col) = colour_share_and_column(&env.render(Camera::EyeInHand, 64), 64, fingers);
    let (front, _) = colour_share_and_column(&env.render(Camera::Agentview, 64), 64, fingers);
    assert!(
        eye > 2.0 * front,
        "close up: fingers {eye} vs {front} of the frame"
    );
    assert!(
        (eye_col - 0.5).abs() < 0.05,
        "centred on the gripper: {eye_col}"
    );
    // Moving the gripper sideways moves the fingers in the front view and
    // leaves them in the middle of the close-up.
    let (_, front_before) =
        colour_share_and_column(&env.render(Camera::Agentview, 64), 64, fingers);
    let towards_the_middle = -start.signum();
    for _ in 0..20 {
        env.step(&[towards_the_middle, 0.0, -1.0]);
    }
    let (_, front_after) = colour_share_and_column(&env.render(Camera::Agentview, 64), 64, fingers);
    let (_, eye_after) = colour_share_and_column(&env.render(Camera::EyeInHand, 64), 64, fingers);
    assert!(
        (front_after - front_before) * towards_the_middle as f64 > 0.1,
        "{front_before} -> {front_after}"
    );
    assert!((eye_after - 0.5).abs() < 0.05, "{eye_after}");
    // In the maze the close-up is centred on the point.
    let mut maze = Task(TaskKind::Maze).env();
    maze.reset(0);
    let (point, col) =
        colour_share_and_column(&maze.render(Camera::EyeInHand, 33), 33, [230, 60, 40]);
    let (far, _) = colour_share_and_column(&maze.render(Camera::Agentview, 33), 33, [230, 60, 40]);
    assert!(
        point > 3.0 * far && (col - 0.5).abs() < 0.05,
        "{point} {far} {col}"
    );
}
