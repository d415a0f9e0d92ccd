//! Compact adjacency of the augmented edges (CSR), for the graph search.

/// Undirected augmented edges as a CSR adjacency (each edge in both rows).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Adjacency {
    offsets: Vec<usize>,
    targets: Vec<u32>,
}

impl Adjacency {
    /// Builds the adjacency of `vertices` vertices from unordered pairs.
    ///
    /// Complexity: O(V + E).
    pub fn from_pairs(vertices: usize, pairs: &[(u32, u32)]) -> Self {
        let mut degree = vec![0usize; vertices + 1];
        for &(a, b) in pairs {
            degree[a as usize + 1] += 1;
            degree[b as usize + 1] += 1;
        }
        for i in 0..vertices {
            degree[i + 1] += degree[i];
        }
        let offsets = degree;
        let mut fill = offsets.clone();
        let mut targets = vec![0u32; offsets[vertices]];
        for &(a, b) in pairs {
            targets[fill[a as usize]] = b;
            fill[a as usize] += 1;
            targets[fill[b as usize]] = a;
            fill[b as usize] += 1;
        }
        Self { offsets, targets }
    }

    /// Augmented neighbours of `v`.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.targets[self.offsets[v]..self.offsets[v + 1]]
    }
}
