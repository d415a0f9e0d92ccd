//! The training subsets of a mixed-skill dataset, as robomimic's
//! multi-human filter keys, defined once: `gsr gen`, `gsr demo`, the Python
//! module and the simulator suites all take them from here.

use crate::env::Skill;

/// The filter keys of a dataset whose episode `i` was recorded by
/// `episodes[i].0` and succeeded if `episodes[i].1`. Successful episodes
/// only, except `failed`:
///
/// * `better`, `okay`, `worse`: one operator each;
/// * `worse_okay`, `worse_better`: two operators;
/// * `worse_better20`: all worse demos and the *first* 20% (rounded) of the
///   better ones in dataset order (the paper's subset; deterministic, so the
///   Rust and Python sides pick the same demos);
/// * `failed`: the unsuccessful attempts.
///
/// Each list is sorted; keys with no episode are kept (empty lists).
pub fn subsets(episodes: &[(Skill, bool)]) -> Vec<(String, Vec<usize>)> {
    let of = |s: Skill| -> Vec<usize> {
        (0..episodes.len())
            .filter(|&i| episodes[i] == (s, true))
            .collect()
    };
    let (better, okay, worse) = (of(Skill::Better), of(Skill::Okay), of(Skill::Worse));
    let join = |a: &[usize], b: &[usize]| {
        let mut v = [a, b].concat();
        v.sort_unstable();
        v
    };
    let better20 = &better[..(better.len() as f64 * 0.2).round() as usize];
    vec![
        ("better".into(), better.clone()),
        ("okay".into(), okay.clone()),
        ("worse".into(), worse.clone()),
        ("worse_okay".into(), join(&worse, &okay)),
        ("worse_better".into(), join(&worse, &better)),
        ("worse_better20".into(), join(&worse, better20)),
        (
            "failed".into(),
            (0..episodes.len()).filter(|&i| !episodes[i].1).collect(),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_by_hand() {
        use Skill::*;
        let eps = [
            (Better, true),
            (Worse, true),
            (Better, true),
            (Okay, true),
            (Better, true),
            (Better, true),
            (Worse, false),
            (Better, true),
            (Worse, true),
        ];
        let keys: std::collections::BTreeMap<_, _> = subsets(&eps).into_iter().collect();
        assert_eq!(keys["better"], vec![0, 2, 4, 5, 7]);
        assert_eq!(keys["worse"], vec![1, 8]);
        assert_eq!(keys["okay"], vec![3]);
        // 20% of 5 better demos: the first one.
        assert_eq!(keys["worse_better20"], vec![0, 1, 8]);
        assert_eq!(keys["worse_okay"], vec![1, 3, 8]);
        assert_eq!(keys["failed"], vec![6]);
        assert_eq!(keys.len(), 7);
    }
}
