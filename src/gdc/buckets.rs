//! Bucketing items by a key into compressed rows (a stable counting sort):
//! the in-edges of the k-NN graph, the image edges of each node and the
//! members of each multigrid aggregate are all built this way.

/// Buckets the `(key, item)` pairs of `items` by key, `key < n`: returns
/// `offsets` (`n + 1` entries) such that the items of key `k` occupy
/// positions `offsets[k]..offsets[k + 1]`, in the order `items` yields
/// them, and calls `place(position, item)` once per item. `items` is
/// walked twice (count, then place), so it must yield the same pairs both
/// times.
pub(super) fn bucket_by_key<T>(
    n: usize,
    items: impl Iterator<Item = (u32, T)> + Clone,
    mut place: impl FnMut(usize, T),
) -> Vec<u32> {
    let mut offsets = vec![0u32; n + 1];
    for (key, _) in items.clone() {
        offsets[key as usize + 1] += 1;
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    let mut fill = offsets.clone();
    for (key, item) in items {
        let slot = &mut fill[key as usize];
        place(*slot as usize, item);
        *slot += 1;
    }
    offsets
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_stable_and_complete() {
        let pairs = [(2u32, 'a'), (0, 'b'), (2, 'c'), (1, 'd'), (0, 'e')];
        let mut out = [' '; 5];
        let offsets = bucket_by_key(4, pairs.iter().copied(), |p, c| out[p] = c);
        assert_eq!(offsets, [0, 2, 3, 5, 5]);
        assert_eq!(out, ['b', 'e', 'd', 'a', 'c']);
        let none = bucket_by_key(3, std::iter::empty::<(u32, ())>(), |_, _| {});
        assert_eq!(none, [0, 0, 0, 0]);
    }
}
