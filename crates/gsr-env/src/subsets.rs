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

/// The name of the demo-count subset with `worse` worse and `better`
/// better demos (the paper's Table IV), and `failed` failed attempts mixed
/// in: `worse50_better10`, `worse50_better10_failed20`.
pub fn count_subset_name(worse: usize, better: usize, failed: usize) -> String {
    let mut name = format!("worse{worse}_better{better}");
    if failed > 0 {
        name.push_str(&format!("_failed{failed}"));
    }
    name
}

/// Whether the subset `name` holds no worse demos (`better`, or a count
/// subset `worse0_better<B>`): the better-only ceiling of a benchmark, what
/// a perfect weighting would reach with the same trainer.
pub fn is_ceiling(name: &str) -> bool {
    name == "better" || name.starts_with("worse0_")
}

/// A demo-count subset ([`count_subset`]) the dataset has too few demos for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{asked} {what} asked for, the dataset has {has}")]
pub struct ShortSubset {
    /// How many were asked for.
    pub asked: usize,
    /// Which demos: `successful worse demos`, `successful better demos` or
    /// `failed attempts`.
    pub what: &'static str,
    /// How many the dataset has.
    pub has: usize,
}

/// The demo-count subset of [`count_subset_name`]: the first `worse`
/// successful worse demos, the first `better` successful better ones and the
/// first `failed` unsuccessful attempts of any operator, in dataset order (so
/// a smaller subset is part of a larger one); an error naming what is short
/// when the dataset has fewer.
pub fn count_subset(
    episodes: &[(Skill, bool)],
    worse: usize,
    better: usize,
    failed: usize,
) -> Result<(String, Vec<usize>), ShortSubset> {
    let mut picked = Vec::with_capacity(worse + better + failed);
    /// Whether an episode (operator, success) belongs to a group.
    type Member = fn(&(Skill, bool)) -> bool;
    let groups: [(&str, usize, Member); 3] = [
        ("successful worse demos", worse, |e| {
            *e == (Skill::Worse, true)
        }),
        ("successful better demos", better, |e| {
            *e == (Skill::Better, true)
        }),
        ("failed attempts", failed, |e| !e.1),
    ];
    for (what, n, member) in groups {
        let of: Vec<usize> = (0..episodes.len())
            .filter(|&i| member(&episodes[i]))
            .take(n)
            .collect();
        if of.len() < n {
            return Err(ShortSubset {
                asked: n,
                what,
                has: of.len(),
            });
        }
        picked.extend(of);
    }
    picked.sort_unstable();
    Ok((count_subset_name(worse, better, failed), picked))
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

    #[test]
    fn count_subsets_take_the_first_successful_demos_of_each_operator() {
        use Skill::*;
        let eps = [
            (Worse, false),
            (Better, true),
            (Worse, true),
            (Worse, true),
            (Better, true),
            (Worse, true),
        ];
        assert_eq!(
            count_subset(&eps, 2, 1, 0).unwrap(),
            ("worse2_better1".to_string(), vec![1, 2, 3])
        );
        assert_eq!(count_subset(&eps, 0, 2, 0).unwrap().1, vec![1, 4]);
        assert_eq!(
            count_subset(&eps, 1, 1, 1).unwrap(),
            ("worse1_better1_failed1".to_string(), vec![0, 1, 2])
        );
        let err = count_subset(&eps, 1, 3, 0).unwrap_err().to_string();
        assert!(
            err.contains("3 successful better") && err.contains("has 2"),
            "{err}"
        );
        let err = count_subset(&eps, 1, 1, 2).unwrap_err().to_string();
        assert!(
            err.contains("2 failed attempts") && err.contains("has 1"),
            "{err}"
        );
    }
}
