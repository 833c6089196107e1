//! Exact k nearest neighbours of every point of a cloud among the others,
//! the self query that builds the GDC graph.
//!
//! A general k-d tree answers one query at a time: a descent, a heap, and a
//! distance per candidate with a branch each. Here every query is a point of
//! the tree, so the queries of one leaf are answered together: the leaf's
//! points are held as three coordinate arrays, each candidate is compared
//! with all of them in one loop the compiler vectorises, and a subtree is
//! skipped when its box is farther from the leaf's box than the worst
//! current k-th distance of any query in the leaf. On the KITTI voxel
//! clouds this is faster than `kiddo`'s per-query search (`cargo bench
//! --bench gdc`; docs/measurements.md#kdtree).
//!
//! # Exactness
//! The result is the k smallest `(squared distance, index)` pairs in
//! lexicographic order, the same as sorting all candidates, with squared
//! distances computed as `((ax-bx)^2 + (ay-by)^2) + (az-bz)^2` in `f32`.
//! Pruning never drops a candidate that could enter: for `q` in box `A` and
//! `c` in box `B`, the per-axis gap `B.lo - A.hi <= c - q` holds in real
//! arithmetic and rounding is monotone, so the box distance computed with
//! the same operations in the same order is `<=` the computed point
//! distance; a subtree is skipped only when its box distance is strictly
//! greater than the bound, so a tie at the bound, which the index could
//! decide, is still examined. The answer therefore does not depend on the
//! tree's shape, the leaf order or the thread count.

use rayon::prelude::*;

/// Points per leaf at most: enough for a leaf to hold every query's k-th
/// neighbour candidate at k = 10, few enough that scanning a leaf for all
/// its queries stays cheap.
const LEAF: usize = 32;

#[derive(Clone, Copy)]
struct Aabb {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        lo: [f32::INFINITY; 3],
        hi: [f32::NEG_INFINITY; 3],
    };

    fn grow(&mut self, p: [f32; 3]) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(p[a]);
            self.hi[a] = self.hi[a].max(p[a]);
        }
    }

    fn union(a: &Aabb, b: &Aabb) -> Aabb {
        let mut u = *a;
        for d in 0..3 {
            u.lo[d] = u.lo[d].min(b.lo[d]);
            u.hi[d] = u.hi[d].max(b.hi[d]);
        }
        u
    }

    /// A lower bound of the computed squared distance between any point of
    /// `self` and any point of `other` (see the module's exactness note).
    #[inline]
    fn dist2(&self, other: &Aabb) -> f32 {
        let gap = |d: usize| {
            let g = (other.lo[d] - self.hi[d]).max(self.lo[d] - other.hi[d]);
            g.max(0.0)
        };
        (gap(0).powi(2) + gap(1).powi(2)) + gap(2).powi(2)
    }
}

/// A balanced tree in implicit layout: node `t` has children `2t + 1` and
/// `2t + 2`, every leaf sits at depth `depth`, and a node's points are a
/// contiguous range of the permuted arrays, halved at each level.
struct Tree {
    depth: u32,
    boxes: Vec<Aabb>,
    /// Original index of each point in tree order.
    ids: Vec<u32>,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

/// The point range of node `t` at `level` (root: level 0, range `0..n`).
fn node_range(n: usize, level: u32, t: usize) -> (usize, usize) {
    let first = (1usize << level) - 1;
    let mut pos = t - first;
    let (mut s, mut e) = (0, n);
    for l in (0..level).rev() {
        let mid = s + (e - s) / 2;
        if pos >> l & 1 == 0 {
            e = mid;
        } else {
            s = mid;
        }
        pos &= !(1 << l);
    }
    (s, e)
}

/// A point and its index, partitioned in place while the tree is built
/// (contiguous records, so the median selection touches no other array).
#[derive(Clone, Copy)]
struct Record {
    p: [f32; 3],
    id: u32,
}

fn build_order(rec: &mut [Record], levels: u32) {
    if levels == 0 || rec.len() < 2 {
        return;
    }
    let mut b = Aabb::EMPTY;
    for r in rec.iter() {
        b.grow(r.p);
    }
    let axis = (0..3)
        .max_by(|&a, &c| (b.hi[a] - b.lo[a]).total_cmp(&(b.hi[c] - b.lo[c])))
        .unwrap_or(0);
    let mid = rec.len() / 2;
    rec.select_nth_unstable_by(mid, |a, c| {
        a.p[axis].total_cmp(&c.p[axis]).then(a.id.cmp(&c.id))
    });
    let (left, right) = rec.split_at_mut(mid);
    if left.len() > 4096 {
        rayon::join(
            || build_order(left, levels - 1),
            || build_order(right, levels - 1),
        );
    } else {
        build_order(left, levels - 1);
        build_order(right, levels - 1);
    }
}

impl Tree {
    fn new(xyz: &[[f32; 3]]) -> Tree {
        let mut rec: Vec<Record> = xyz
            .iter()
            .enumerate()
            .filter(|(_, p)| p.iter().all(|c| c.is_finite()))
            .map(|(i, &p)| Record { p, id: i as u32 })
            .collect();
        let n = rec.len();
        let mut depth = 0u32;
        while n.div_ceil(1 << depth) > LEAF {
            depth += 1;
        }
        build_order(&mut rec, depth);
        let ids: Vec<u32> = rec.iter().map(|r| r.id).collect();
        let coord = |a: usize| -> Vec<f32> { rec.iter().map(|r| r.p[a]).collect() };
        let (x, y, z) = (coord(0), coord(1), coord(2));
        let first_leaf = (1usize << depth) - 1;
        let mut boxes = vec![Aabb::EMPTY; first_leaf + (1 << depth)];
        boxes[first_leaf..]
            .par_iter_mut()
            .enumerate()
            .for_each(|(l, b)| {
                let (s, e) = node_range(n, depth, first_leaf + l);
                for p in s..e {
                    b.grow([x[p], y[p], z[p]]);
                }
            });
        for t in (0..first_leaf).rev() {
            boxes[t] = Aabb::union(&boxes[2 * t + 1], &boxes[2 * t + 2]);
        }
        Tree {
            depth,
            boxes,
            ids,
            x,
            y,
            z,
        }
    }
}

/// Lanes of one distance batch: the queries of a leaf are compared with a
/// candidate eight at a time, and the comparisons are packed into a bit
/// mask so that only the few queries a candidate improves take a branch.
const LANES: usize = 8;
const BATCHES: usize = LEAF.div_ceil(LANES);

/// Per-leaf working set, reused across the leaves a thread handles.
struct Scratch {
    /// `k` best candidates per query of the leaf as sorted keys
    /// `distance bits << 32 | index` (see [`key`]); `u64::MAX` is empty.
    top: Vec<u64>,
    /// Query coordinates; lanes past the leaf's points hold NaN, whose
    /// distance compares false with every bound.
    q: [[[f32; LANES]; BATCHES]; 3],
    /// The k-th distance of each query (infinite until it has `k`).
    bound: [[f32; LANES]; BATCHES],
    stack: Vec<usize>,
}

/// A candidate as one integer that orders like `(distance, index)`: a
/// squared distance is a non-negative finite `f32` (or `+inf`), whose bit
/// pattern increases with its value, so comparing keys compares distances
/// first and indices on ties, without a branch.
#[inline]
fn key(d: f32, index: u32) -> u64 {
    (u64::from(d.to_bits()) << 32) | u64::from(index)
}

/// The distance a full list's worst key bounds, `+inf` while not full.
#[inline]
fn bound_of(worst: u64) -> f32 {
    if worst == u64::MAX {
        f32::INFINITY
    } else {
        f32::from_bits((worst >> 32) as u32)
    }
}

/// `k` nearest neighbours of every point, nearest first, ties by index;
/// row `i` lists point indices and never `i`, unused slots hold
/// `u32::MAX` (fewer than `k` other points, or non-finite coordinates,
/// which are neither queried nor found).
pub fn all_knn(xyz: &[[f32; 3]], k: usize) -> Vec<u32> {
    let mut out = vec![u32::MAX; xyz.len() * k];
    if k == 0 || xyz.len() < 2 {
        return out;
    }
    let tree = Tree::new(xyz);
    let n = tree.ids.len();
    let first_leaf = (1usize << tree.depth) - 1;
    let leaves = 1usize << tree.depth;
    let mut by_tree_order = vec![u32::MAX; n * k];
    let mut chunks: Vec<&mut [u32]> = Vec::with_capacity(leaves);
    let mut rest = by_tree_order.as_mut_slice();
    for l in 0..leaves {
        let (s, e) = node_range(n, tree.depth, first_leaf + l);
        let (head, tail) = rest.split_at_mut((e - s) * k);
        chunks.push(head);
        rest = tail;
    }
    chunks
        .into_par_iter()
        .enumerate()
        .with_min_len(8)
        .for_each_init(
            || Scratch {
                top: Vec::new(),
                q: [[[f32::NAN; LANES]; BATCHES]; 3],
                bound: [[f32::INFINITY; LANES]; BATCHES],
                stack: Vec::new(),
            },
            |scratch, (l, rows)| {
                // k = 10 (the default) gets its own copy with the list
                // length known, so the insertion network is unrolled.
                if k == 10 {
                    query_leaf::<10>(&tree, k, first_leaf + l, rows, scratch)
                } else {
                    query_leaf::<0>(&tree, k, first_leaf + l, rows, scratch)
                }
            },
        );
    // Back to point order as a parallel gather (left-out points keep
    // their empty rows).
    let mut position = vec![u32::MAX; xyz.len()];
    for (p, &id) in tree.ids.iter().enumerate() {
        position[id as usize] = p as u32;
    }
    out.par_chunks_mut(k)
        .zip(&position)
        .with_min_len(1024)
        .for_each(|(row, &p)| {
            if p != u32::MAX {
                let p = p as usize;
                row.copy_from_slice(&by_tree_order[p * k..(p + 1) * k]);
            }
        });
    out
}

/// Answers the queries of `leaf`; `K` is `k` when known at compile time,
/// 0 otherwise.
fn query_leaf<const K: usize>(
    tree: &Tree,
    k: usize,
    leaf: usize,
    rows: &mut [u32],
    s: &mut Scratch,
) {
    let k = if K == 0 { k } else { K };
    let n = tree.ids.len();
    let (qs, qe) = node_range(n, tree.depth, leaf);
    let m = qe - qs;
    let batches = m.div_ceil(LANES);
    s.top.clear();
    s.top.resize(m * k, u64::MAX);
    for b in 0..BATCHES {
        for l in 0..LANES {
            let p = qs + b * LANES + l;
            let inside = p < qe;
            s.q[0][b][l] = if inside { tree.x[p] } else { f32::NAN };
            s.q[1][b][l] = if inside { tree.y[p] } else { f32::NAN };
            s.q[2][b][l] = if inside { tree.z[p] } else { f32::NAN };
            // Padding lanes accept nothing.
            s.bound[b][l] = if inside {
                f32::INFINITY
            } else {
                f32::NEG_INFINITY
            };
        }
    }
    let qids = &tree.ids[qs..qe];

    let first_leaf = (1usize << tree.depth) - 1;
    let scan = |node: usize, s: &mut Scratch| {
        // Batches with a query that the node's box could still serve:
        // the point-to-box distance bounds every candidate's from below
        // (same argument as for boxes, see the module's note).
        let bx = &tree.boxes[node];
        let mut active = [0usize; BATCHES];
        let mut count = 0;
        for b in 0..batches {
            let mut any = false;
            for l in 0..LANES {
                let gap = |a: usize| {
                    let q = s.q[a][b][l];
                    (bx.lo[a] - q).max(q - bx.hi[a]).max(0.0)
                };
                let d = (gap(0).powi(2) + gap(1).powi(2)) + gap(2).powi(2);
                any |= d <= s.bound[b][l];
            }
            active[count] = b;
            count += usize::from(any);
        }
        let (cs, ce) = node_range(n, tree.depth, node);
        for c in cs..ce {
            let (cx, cy, cz, cid) = (tree.x[c], tree.y[c], tree.z[c], tree.ids[c]);
            for &b in &active[..count] {
                let (qx, qy, qz, bound) = (&s.q[0][b], &s.q[1][b], &s.q[2][b], &s.bound[b]);
                let mut d = [0.0f32; LANES];
                let mut mask = 0u32;
                for l in 0..LANES {
                    d[l] = ((qx[l] - cx).powi(2) + (qy[l] - cy).powi(2)) + (qz[l] - cz).powi(2);
                    mask |= u32::from(d[l] <= bound[l]) << l;
                }
                while mask != 0 {
                    let l = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let q = b * LANES + l;
                    if qids[q] == cid {
                        continue;
                    }
                    let top = &mut s.top[q * k..(q + 1) * k];
                    insert::<K>(top, key(d[l], cid));
                    s.bound[b][l] = bound_of(top[k - 1]);
                }
            }
        }
    };
    let worst = |s: &Scratch| {
        s.bound[..batches]
            .iter()
            .flatten()
            .zip(0..m)
            .fold(0.0f32, |a, (&b, _)| a.max(b))
    };

    scan(leaf, s);
    let mut limit = worst(s);
    let home = tree.boxes[leaf];
    s.stack.clear();
    s.stack.push(0);
    while let Some(t) = s.stack.pop() {
        if t == leaf || home.dist2(&tree.boxes[t]) > limit {
            continue;
        }
        if t >= first_leaf {
            scan(t, s);
            limit = worst(s);
            continue;
        }
        let (a, b) = (2 * t + 1, 2 * t + 2);
        let (da, db) = (home.dist2(&tree.boxes[a]), home.dist2(&tree.boxes[b]));
        // The nearer child is popped first, so bounds shrink early.
        if da <= db {
            s.stack.push(b);
            s.stack.push(a);
        } else {
            s.stack.push(a);
            s.stack.push(b);
        }
    }
    for q in 0..m {
        for (slot, &t) in rows[q * k..(q + 1) * k]
            .iter_mut()
            .zip(&s.top[q * k..(q + 1) * k])
        {
            if t != u64::MAX {
                *slot = t as u32;
            }
        }
    }
}

/// Inserts `c` into the sorted list `top`, dropping its last entry: with
/// `a` the list before, the new entry `j` is `min(a[j], max(a[j-1], c))`,
/// a fixed sequence of compare-and-selects instead of a search whose
/// branches the processor cannot predict (insertions are frequent: ~20 a
/// query). Empty slots hold `u64::MAX`, so a list that is not yet full
/// fills from the front. A `c` that is not smaller than the last entry
/// leaves the list unchanged.
#[inline]
fn insert<const K: usize>(top: &mut [u64], c: u64) {
    if K > 0 {
        if let Ok(fixed) = <&mut [u64; K]>::try_from(&mut *top) {
            for j in (1..K).rev() {
                fixed[j] = fixed[j].min(fixed[j - 1].max(c));
            }
            fixed[0] = fixed[0].min(c);
            return;
        }
    }
    for j in (1..top.len()).rev() {
        top[j] = top[j].min(top[j - 1].max(c));
    }
    if let Some(first) = top.first_mut() {
        *first = (*first).min(c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gdc::graph::brute_force_graph;

    fn lcg_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = crate::gdc::test_rng::Lcg::new(seed);
        let mut next = || rng.f32();
        (0..n)
            .map(|_| [next() * 10.0, next(), next() * 30.0])
            .collect()
    }

    #[test]
    fn node_ranges_tile_each_level() {
        for n in [1usize, 2, 3, 31, 32, 33, 1000, 4097] {
            for level in 0..6u32 {
                let first = (1usize << level) - 1;
                let mut next = 0;
                for t in first..first + (1 << level) {
                    let (s, e) = node_range(n, level, t);
                    assert_eq!(s, next, "n {n} level {level} node {t}");
                    assert!(e >= s);
                    next = e;
                }
                assert_eq!(next, n);
            }
        }
    }

    #[test]
    fn equals_brute_force_including_ties() {
        for (n, k, seed) in [
            (2000, 10, 1u64),
            (333, 10, 2),
            (50, 7, 3),
            (12, 10, 4),
            (500, 40, 5),
        ] {
            let mut pts = lcg_cloud(n, seed);
            // Exact duplicates and equidistant points on a lattice make
            // ties that only the index can break.
            for i in 0..n / 10 {
                pts[i * 10] = [(i % 4) as f32, 0.5, (i / 4) as f32];
            }
            if n > 20 {
                pts[n - 1] = pts[0];
                pts[n - 2] = pts[0];
            }
            let got = all_knn(&pts, k);
            let want = brute_force_graph(&pts, k).neighbours;
            assert_eq!(got, want, "n {n} k {k}");
        }
    }

    #[test]
    fn non_finite_points_are_left_out() {
        let mut pts = lcg_cloud(200, 9);
        pts[7] = [f32::NAN, 0.0, 1.0];
        pts[8] = [0.0, f32::INFINITY, 1.0];
        let got = all_knn(&pts, 10);
        for i in [7usize, 8] {
            assert!(got[i * 10..(i + 1) * 10].iter().all(|&j| j == u32::MAX));
        }
        assert!(!got.contains(&7) && !got.contains(&8));
        let finite: Vec<u32> = (0..200u32).filter(|&i| i != 7 && i != 8).collect();
        let sub: Vec<[f32; 3]> = finite.iter().map(|&i| pts[i as usize]).collect();
        let want = brute_force_graph(&sub, 10).neighbours;
        for (r, &i) in finite.iter().enumerate() {
            let row: Vec<u32> = want[r * 10..(r + 1) * 10]
                .iter()
                .map(|&j| finite[j as usize])
                .collect();
            assert_eq!(got[i as usize * 10..(i as usize + 1) * 10], row[..]);
        }
    }

    #[test]
    fn same_distances_as_kiddo_on_a_large_surface_cloud() {
        use kiddo::dist::SquaredEuclidean;
        use kiddo::kd_tree::KdTree;
        use kiddo::leaf_strategy::FlatVec;
        use kiddo::stem_strategy::Eytzinger;
        // 40k points on a noisy ground plane and a wall, the shape of a
        // pseudo-LiDAR cloud, too many for the brute force.
        let mut rng = crate::gdc::test_rng::Lcg::new(77);
        let mut next = || rng.f32();
        let pts: Vec<[f32; 3]> = (0..40_000)
            .map(|i| {
                let (a, b, e) = (next() * 20.0 - 10.0, next() * 60.0, next() * 0.05);
                if i % 3 == 0 {
                    [a, 1.6 - b * 0.04 + e, 30.0 + e]
                } else {
                    [a, 1.6 + e, b + 1.0]
                }
            })
            .collect();
        let got = all_knn(&pts, 10);
        let tree: KdTree<f32, u32, Eytzinger, FlatVec<f32, u32, 3, 32>, 3, 32> =
            KdTree::new_from_slice(&pts).expect("finite points");
        let k11 = std::num::NonZeroUsize::new(11).unwrap();
        let d2 = |a: &[f32; 3], b: &[f32; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)) + (a[2] - b[2]).powi(2)
        };
        for (i, p) in pts.iter().enumerate().step_by(7) {
            let want: Vec<u32> = tree
                .query(p)
                .nearest_n::<SquaredEuclidean<f32>>(k11)
                .execute()
                .iter()
                .filter(|nn| nn.item as usize != i)
                .map(|nn| nn.item)
                .collect();
            let mut want: Vec<f32> = want.iter().map(|&j| d2(p, &pts[j as usize])).collect();
            want.sort_by(f32::total_cmp);
            want.truncate(10);
            let have: Vec<f32> = got[i * 10..(i + 1) * 10]
                .iter()
                .map(|&j| d2(p, &pts[j as usize]))
                .collect();
            assert_eq!(have, want, "point {i}");
        }
    }

    #[test]
    fn fewer_points_than_k() {
        let pts = lcg_cloud(5, 11);
        let got = all_knn(&pts, 10);
        let want = brute_force_graph(&pts, 10).neighbours;
        assert_eq!(got, want);
        assert!(all_knn(&pts[..1], 10).iter().all(|&j| j == u32::MAX));
    }
}
