//! A small set of blocked (removed) undirected edges, by viewpoint index.

/// Unordered index pairs, stored canonically (`(min, max)`, sorted, deduplicated) so that equal sets
/// compare and hash equal whatever order the edges were given in: usable as a `HashMap` key.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BlockedEdges {
    pairs: Vec<(u32, u32)>,
}

impl BlockedEdges {
    /// The empty set (the unobstructed graph).
    pub fn none() -> Self {
        Self::default()
    }

    /// Builds the canonical set from `(a, b)` index pairs (either orientation).
    pub fn from_pairs<I: IntoIterator<Item = (usize, usize)>>(pairs: I) -> Self {
        let mut pairs: Vec<(u32, u32)> = pairs.into_iter().map(|(a, b)| canon(a, b)).collect();
        pairs.sort_unstable();
        pairs.dedup();
        Self { pairs }
    }

    /// Adds one edge.
    pub fn insert(&mut self, a: usize, b: usize) {
        let p = canon(a, b);
        if let Err(pos) = self.pairs.binary_search(&p) {
            self.pairs.insert(pos, p);
        }
    }

    /// Whether the undirected edge `{a, b}` is blocked.
    #[inline]
    pub fn contains(&self, a: usize, b: usize) -> bool {
        if self.pairs.is_empty() {
            return false;
        }
        let p = canon(a, b);
        self.pairs.contains(&p)
    }

    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// The canonical pairs `(min, max)` in ascending order.
    pub fn pairs(&self) -> impl ExactSizeIterator<Item = (usize, usize)> + '_ {
        self.pairs.iter().map(|&(a, b)| (a as usize, b as usize))
    }
}

/// Whether `{a, b}` is in `blocked` (free-function form of [`BlockedEdges::contains`]).
#[inline]
pub fn is_blocked(blocked: &BlockedEdges, a: usize, b: usize) -> bool {
    blocked.contains(a, b)
}

#[inline]
fn canon(a: usize, b: usize) -> (u32, u32) {
    let (a, b) = (a as u32, b as u32);
    if a <= b { (a, b) } else { (b, a) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn canonical_form_ignores_order_and_orientation() {
        let a = BlockedEdges::from_pairs([(5, 2), (1, 9)]);
        let b = BlockedEdges::from_pairs([(9, 1), (2, 5), (1, 9)]);
        assert_eq!(a, b);
        assert_eq!(a.pairs().collect::<Vec<_>>(), vec![(1, 9), (2, 5)]);
        let mut m = HashMap::new();
        m.insert(a.clone(), 1);
        assert_eq!(m.get(&b), Some(&1));
        assert!(a.contains(2, 5) && a.contains(5, 2) && !a.contains(2, 9));
        let mut c = BlockedEdges::none();
        c.insert(9, 1);
        c.insert(5, 2);
        c.insert(2, 5);
        assert_eq!(c, a);
        assert!(is_blocked(&c, 1, 9));
    }
}
