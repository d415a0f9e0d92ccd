//! Vertex set and frame ownership (docs/definition.md §1; paper §IV-B "Building Vertex Set").

use crate::input::Episodes;

/// The graph's data vertices: frames `0, n, 2n, ...` of each episode plus its
/// final frame, indexed episode by episode in frame order. The virtual goal
/// vertex `g` has no entry here; the graph code treats it separately.
#[derive(Debug, Clone, PartialEq)]
pub struct Vertices {
    /// Global frame index of each vertex.
    pub frame: Vec<usize>,
    /// Episode of each vertex.
    pub episode: Vec<u32>,
    /// `first[e]..first[e + 1]` are the vertices of episode `e`.
    pub first: Vec<usize>,
}

impl Vertices {
    /// Picks the vertices of every episode with stride `n` (`n >= 1`).
    ///
    /// Complexity: O(frames / n + episodes).
    pub fn new(episodes: &Episodes, n: usize) -> Self {
        let mut frame = Vec::new();
        let mut episode = Vec::new();
        let mut first = Vec::with_capacity(episodes.len() + 1);
        for e in 0..episodes.len() {
            first.push(frame.len());
            let range = episodes.frame_range(e);
            let last = range.end - 1;
            frame.extend(range.clone().step_by(n));
            if *frame.last().expect("episode has frames") != last {
                frame.push(last);
            }
            episode.resize(frame.len(), e as u32);
        }
        first.push(frame.len());
        Self {
            frame,
            episode,
            first,
        }
    }

    /// How many vertices [`Vertices::new`] picks, without picking them.
    pub fn count(episodes: &Episodes, n: usize) -> usize {
        (0..episodes.len())
            .map(|e| {
                let frames = episodes.frame_range(e).len();
                (frames - 1) / n + 1 + usize::from(!(frames - 1).is_multiple_of(n))
            })
            .sum()
    }

    /// Number of vertices (the goal vertex excluded).
    pub fn len(&self) -> usize {
        self.frame.len()
    }

    /// Whether there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.frame.is_empty()
    }

    /// Whether vertex `v` is the final vertex of its episode.
    pub fn is_last(&self, v: usize) -> bool {
        self.first[self.episode[v] as usize + 1] == v + 1
    }

    /// Whether vertex `v` is the first vertex of its episode.
    pub fn is_first(&self, v: usize) -> bool {
        self.first[self.episode[v] as usize] == v
    }

    /// The frames vertex `v` owns (§1): from its own up to the next
    /// vertex's frame; the final vertex of an episode owns only the final frame.
    pub fn owned_frames(&self, v: usize) -> std::ops::Range<usize> {
        let end = if self.is_last(v) {
            self.frame[v] + 1
        } else {
            self.frame[v + 1]
        };
        self.frame[v]..end
    }

    /// The vertex owning every frame ([`Vertices::owned_frames`]).
    pub fn owner_of_frames(&self, frames: usize) -> Vec<u32> {
        let mut owner = Vec::with_capacity(frames);
        for v in 0..self.len() {
            owner.resize(self.owned_frames(v).end, v as u32);
        }
        debug_assert_eq!(owner.len(), frames);
        owner
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stride_picks_multiples_and_the_final_frame() {
        // Episode 0: frames 0..=6 (T = 6), episode 1: frames 7..=11 (T = 4).
        let ep = Episodes::new(&[7, 12], 12, None).unwrap();
        let v = Vertices::new(&ep, 3);
        assert_eq!(v.frame, vec![0, 3, 6, 7, 10, 11]);
        assert_eq!(v.episode, vec![0, 0, 0, 1, 1, 1]);
        assert_eq!(v.first, vec![0, 3, 6]);
        assert_eq!(
            v.owner_of_frames(12),
            vec![0, 0, 0, 1, 1, 1, 2, 3, 3, 3, 4, 5]
        );
        assert!(v.is_last(2) && v.is_first(3) && !v.is_last(3));
    }

    #[test]
    fn stride_one_makes_every_frame_a_vertex() {
        let ep = Episodes::new(&[2, 5], 5, None).unwrap();
        let v = Vertices::new(&ep, 1);
        assert_eq!(v.frame, vec![0, 1, 2, 3, 4]);
        assert_eq!(v.owner_of_frames(5), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn the_count_is_the_number_picked() {
        let ep = Episodes::new(&[2, 9, 10 + 9, 30, 61], 61, None).unwrap();
        for n in 1..12 {
            assert_eq!(
                Vertices::count(&ep, n),
                Vertices::new(&ep, n).len(),
                "n = {n}"
            );
        }
    }
}
