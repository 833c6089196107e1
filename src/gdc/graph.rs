//! The directed k-NN graph on the pseudo-LiDAR points (stereo depth only),
//! stored as fixed-width rows, and its connected components.

use rayon::prelude::*;

use super::buckets::bucket_by_key;

/// `n` rows of `k` neighbour indices; row `i` never contains `i`. Rows may
/// be shorter than `k` when there are fewer than `k + 1` points: the unused
/// slots hold `u32::MAX`.
#[derive(Clone, Debug)]
pub struct KnnGraph {
    pub k: usize,
    pub neighbours: Vec<u32>,
}

impl KnnGraph {
    pub fn len(&self) -> usize {
        self.neighbours.len() / self.k.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.neighbours.is_empty()
    }

    /// The neighbours of node `i`.
    #[inline]
    pub fn row(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.neighbours[i * self.k..(i + 1) * self.k]
            .iter()
            .filter(|&&j| j != u32::MAX)
            .map(|&j| j as usize)
    }
}

/// Exact k nearest neighbours of every point, nearest first, equal
/// distances by index (see [`super::kdtree`]). The graph does not depend
/// on the thread count.
pub fn knn_graph(xyz: &[[f32; 3]], k: usize) -> KnnGraph {
    KnnGraph {
        k,
        neighbours: super::kdtree::all_knn(xyz, k),
    }
}

/// Approximate k-NN for clouds where every node is its own pixel (no
/// voxels): a pseudo-LiDAR point's 3-D neighbours project next to it, so
/// the candidates are the kept pixels in a `(2 half_rows + 1) x
/// (2 half_cols + 1)` image window, ranked by 3-D distance (ties by index).
/// Exact whenever the true neighbours lie in the window; how often they do
/// on KITTI, and what the difference does to accuracy, is measured in
/// docs/measurements.md#knn-agreement (`examples/knn_agreement.rs`).
pub fn image_window_graph(
    node_of_pixel: &[u32],
    width: usize,
    pixel_of_node: &[u32],
    xyz: &[[f32; 3]],
    k: usize,
    half_rows: usize,
    half_cols: usize,
) -> KnnGraph {
    let n = xyz.len();
    let height = node_of_pixel.len().checked_div(width).unwrap_or(0);
    let mut neighbours = vec![u32::MAX; n * k];
    if k == 0 {
        return KnnGraph { k, neighbours };
    }
    neighbours
        .par_chunks_mut(k)
        .enumerate()
        .with_min_len(512)
        .for_each_init(
            || Vec::with_capacity(k + 1),
            |top: &mut Vec<(f32, u32)>, (i, row)| {
                top.clear();
                let p = pixel_of_node[i] as usize;
                let (u, v) = (p % width, p / width);
                let (u0, u1) = (u.saturating_sub(half_cols), (u + half_cols + 1).min(width));
                // Rows nearest the centre first, so the k-th distance
                // shrinks early and most candidates are rejected by one
                // comparison.
                for dv in 0..=half_rows {
                    let rows = [v.checked_sub(dv), (dv > 0).then_some(v + dv)];
                    for vv in rows.into_iter().flatten().filter(|&vv| vv < height) {
                        for &j in &node_of_pixel[vv * width + u0..vv * width + u1] {
                            if j == u32::MAX || j as usize == i {
                                continue;
                            }
                            push_bounded(top, k, (dist2(&xyz[i], &xyz[j as usize]), j));
                        }
                    }
                }
                for (slot, &(_, j)) in row.iter_mut().zip(top.iter()) {
                    *slot = j;
                }
            },
        );
    KnnGraph { k, neighbours }
}

/// Keeps the `k` smallest `(distance, index)` pairs of a stream, sorted.
#[inline]
fn push_bounded(top: &mut Vec<(f32, u32)>, k: usize, c: (f32, u32)) {
    let less = |a: &(f32, u32), b: &(f32, u32)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    if top.len() == k {
        match top.last() {
            Some(worst) if less(&c, worst) => {
                top.pop();
            }
            _ => return,
        }
    }
    // Insertion by shifting: `Vec::insert` calls memmove, which costs more
    // than moving ten entries by hand.
    top.push(c);
    let mut pos = top.len() - 1;
    while pos > 0 && less(&c, &top[pos - 1]) {
        top[pos] = top[pos - 1];
        pos -= 1;
    }
    top[pos] = c;
}

/// The same graph by exhaustive search, for tests and tiny inputs.
pub fn brute_force_graph(xyz: &[[f32; 3]], k: usize) -> KnnGraph {
    let n = xyz.len();
    let mut neighbours = vec![u32::MAX; n * k];
    for i in 0..n {
        let mut cand: Vec<(f32, u32)> = (0..n)
            .filter(|&j| j != i)
            .map(|j| (dist2(&xyz[i], &xyz[j]), j as u32))
            .collect();
        cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (slot, (_, j)) in neighbours[i * k..(i + 1) * k].iter_mut().zip(cand) {
            *slot = j;
        }
    }
    KnnGraph { k, neighbours }
}

#[inline]
fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Connected components of the graph with edges taken as undirected;
/// returns a component label per node (labels are the smallest node index
/// of the component, so they are deterministic).
pub fn components(graph: &KnnGraph, extra: &[(u32, u32)], n: usize) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let p = parent[x as usize];
            parent[x as usize] = parent[p as usize];
            x = p;
        }
        x
    }
    let knn = (0..n).flat_map(|i| graph.row(i).map(move |j| (i as u32, j as u32)));
    for (i, j) in knn.chain(extra.iter().copied()) {
        {
            let (a, b) = (find(&mut parent, i), find(&mut parent, j));
            if a != b {
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                parent[hi as usize] = lo;
            }
        }
    }
    (0..n as u32).map(|i| find(&mut parent, i)).collect()
}

/// Edges between the nodes of vertically adjacent pixels whose points are
/// closer than `max_relative` times their depth. A k-NN graph on a clean
/// surface seen at range links points within an image row only (the row
/// spacing on the ground grows with depth squared), which would leave rows
/// without a landmark disconnected; these edges join rows along surfaces
/// but not across depth edges. Sorted and without duplicates.
pub fn image_edges(
    node_of_pixel: &[u32],
    width: usize,
    xyz: &[[f32; 3]],
    max_relative: f32,
) -> Vec<(u32, u32)> {
    let mut edges = Vec::new();
    if width == 0 {
        return edges;
    }
    for (&a, &b) in node_of_pixel.iter().zip(node_of_pixel.iter().skip(width)) {
        if a == u32::MAX || b == u32::MAX || a == b {
            continue;
        }
        let (pa, pb) = (&xyz[a as usize], &xyz[b as usize]);
        let limit = max_relative * pa[2].min(pb[2]);
        if dist2(pa, pb) < limit * limit {
            edges.push((a.min(b), a.max(b)));
        }
    }
    edges.sort_unstable();
    edges.dedup();
    edges
}

/// The transpose of the directed graph in compressed rows: for each node,
/// the (row, slot) positions that point at it, in increasing order.
#[derive(Clone, Debug)]
pub struct Incoming {
    pub offsets: Vec<u32>,
    /// Flat index `row * k + slot` into the forward graph.
    pub entries: Vec<u32>,
    /// The row (source node) of each entry: `entries[e] / k`, stored
    /// because a division per edge dominated building the systems.
    pub sources: Vec<u32>,
}

pub fn incoming(graph: &KnnGraph, n: usize) -> Incoming {
    let k = graph.k.max(1);
    let edges = graph
        .neighbours
        .chunks(k)
        .enumerate()
        .flat_map(move |(row, slots)| {
            slots
                .iter()
                .enumerate()
                .filter(|(_, &j)| j != u32::MAX)
                .map(move |(slot, &j)| (j, ((row * k + slot) as u32, row as u32)))
        });
    let total = graph.neighbours.iter().filter(|&&j| j != u32::MAX).count();
    let mut entries = vec![0u32; total];
    let mut sources = vec![0u32; total];
    let offsets = bucket_by_key(n, edges, |pos, (entry, source)| {
        entries[pos] = entry;
        sources[pos] = source;
    });
    Incoming {
        offsets,
        entries,
        sources,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> Vec<[f32; 3]> {
        // A deterministic pseudo-random cloud with some exact duplicates.
        let mut rng = crate::gdc::test_rng::Lcg::new(12345);
        let mut next = || rng.f32();
        let mut pts: Vec<[f32; 3]> = (0..n)
            .map(|_| [next() * 10.0, next(), next() * 30.0])
            .collect();
        pts[5] = pts[3];
        pts
    }

    #[test]
    fn tree_graph_matches_brute_force() {
        // Identical rows, ties included: the cloud has a duplicate, and
        // equal distances are ordered by index in both.
        let pts = cloud(800);
        assert_eq!(
            knn_graph(&pts, 10).neighbours,
            brute_force_graph(&pts, 10).neighbours
        );
    }

    #[test]
    fn components_and_incoming() {
        let mut pts: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 0.0]).collect();
        pts.extend((0..5).map(|i| [100.0 + i as f32, 0.0, 0.0]));
        let g = knn_graph(&pts, 2);
        let c = components(&g, &[], pts.len());
        assert!(components(&g, &[(0, 7)], pts.len()).iter().all(|&l| l == 0));
        assert_eq!(c[..5], [0; 5]);
        assert_eq!(c[5..], [5; 5]);
        let inc = incoming(&g, pts.len());
        assert_eq!(inc.entries.len(), 20);
        for j in 0..pts.len() {
            for e in &inc.entries[inc.offsets[j] as usize..inc.offsets[j + 1] as usize] {
                assert_eq!(g.neighbours[*e as usize] as usize, j);
            }
            for (e, s) in inc.entries.iter().zip(&inc.sources) {
                assert_eq!(*e as usize / g.k, *s as usize);
            }
        }
    }

    #[test]
    fn tiny_inputs() {
        assert!(knn_graph(&[], 10).is_empty());
        let g = knn_graph(&[[0.0, 0.0, 0.0]], 10);
        assert_eq!(g.row(0).count(), 0);
        let g = knn_graph(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 10);
        assert_eq!(g.row(0).collect::<Vec<_>>(), vec![1]);
    }
}
