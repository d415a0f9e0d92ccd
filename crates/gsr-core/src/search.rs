//! Graph search: shortest path length from every vertex to the goal
//! (docs/definition.md §5; paper §IV-C, `d(v, g)`).

use std::collections::VecDeque;

use crate::graph::Adjacency;
use crate::input::Episodes;
use crate::vertices::Vertices;

/// Marks a vertex that cannot reach the goal (`d = +inf`).
pub const UNREACHABLE: u32 = u32::MAX;

/// `d(v)`: unit-cost shortest path length from `v` to the goal vertex `g`.
///
/// Directed edges are `v_i -> v_{i+1}` within an episode, final vertex of a
/// successful episode `-> g`, and augmented edges both ways. Breadth-first
/// search from `g` over reversed edges. Complexity: O(V + E).
pub fn distances_to_goal(vertices: &Vertices, episodes: &Episodes, aug: &Adjacency) -> Vec<u32> {
    let mut d = vec![UNREACHABLE; vertices.len()];
    let mut queue = VecDeque::new();
    for e in 0..episodes.len() {
        if episodes.success(e) {
            let last = vertices.first[e + 1] - 1;
            d[last] = 1;
            queue.push_back(last);
        }
    }
    while let Some(x) = queue.pop_front() {
        let next = d[x] + 1;
        let dataset_pred = (!vertices.is_first(x)).then(|| x - 1);
        for y in dataset_pred
            .into_iter()
            .chain(aug.neighbors(x).iter().map(|&y| y as usize))
        {
            if d[y] == UNREACHABLE {
                d[y] = next;
                queue.push_back(y);
            }
        }
    }
    d
}
