//! Regression trees over split tests on the input channels (docs/DESIGN.md §5).

use crate::plane::Plane;

/// `ch(p + o1) < τ` (`o2 = None`) or `ch(p + o1) − ch(p + o2) < τ`, offsets clamped at borders.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitTest {
    pub channel: u16,
    pub o1: (i8, i8),
    pub o2: Option<(i8, i8)>,
    pub threshold: f32,
}

impl SplitTest {
    /// The value the test compares with its threshold, at pixel (x, y).
    #[inline]
    pub fn value(&self, channels: &[Plane], x: usize, y: usize) -> f32 {
        let ch = &channels[self.channel as usize];
        let at = |o: (i8, i8)| {
            let xx = (x as isize + o.0 as isize).clamp(0, ch.width as isize - 1) as usize;
            let yy = (y as isize + o.1 as isize).clamp(0, ch.height as isize - 1) as usize;
            ch.data[yy * ch.width + xx]
        };
        match self.o2 {
            None => at(self.o1),
            Some(o2) => at(self.o1) - at(o2),
        }
    }

    #[inline]
    pub fn goes_left(&self, channels: &[Plane], x: usize, y: usize) -> bool {
        self.value(channels, x, y) < self.threshold
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    Leaf(u32),
    Split {
        test: SplitTest,
        left: u32,
        right: u32,
    },
}

/// The input channels with their borders replicated `pad` pixels outwards: a split test with
/// offsets up to `pad` reads them without clamping, and sees what the clamped read would.
pub struct PaddedChannels {
    pub width: usize,
    pub height: usize,
    pub pad: usize,
    stride: usize,
    /// All channels, one padded plane after another (a node's offsets include its plane's).
    data: Vec<f32>,
}

impl PaddedChannels {
    pub fn new(channels: &[Plane], pad: usize) -> PaddedChannels {
        let (w, h) = (channels[0].width, channels[0].height);
        let stride = w + 2 * pad;
        let mut data = Vec::with_capacity(channels.len() * stride * (h + 2 * pad));
        for c in channels {
            for py in 0..h + 2 * pad {
                let row = &c.data[py.saturating_sub(pad).min(h - 1) * w..][..w];
                data.extend(std::iter::repeat_n(row[0], pad));
                data.extend_from_slice(row);
                data.extend(std::iter::repeat_n(row[w - 1], pad));
            }
        }
        PaddedChannels {
            width: w,
            height: h,
            pad,
            stride,
            data,
        }
    }

    /// Padding that covers every split offset of `trees`.
    pub fn pad_for(trees: &[Tree]) -> usize {
        trees.iter().map(Tree::max_offset).max().unwrap_or(0)
    }
}

/// A node flattened for branch-free evaluation on padded channels. A leaf points to itself,
/// so every pixel can take the same number of steps.
#[derive(Clone, Copy, Default)]
struct FlatNode {
    /// Offset of the (first) value from the pixel, into the concatenated padded channels.
    off1: isize,
    /// The second offset of a difference test; `off1` for a single-value test.
    off2: isize,
    /// All ones for a difference test, 0 for a single value: the second value is masked to
    /// +0 without a branch (a − 0 = a exactly).
    diff_mask: u32,
    threshold: f32,
    /// [right, left]: indexed by `value < threshold`.
    children: [u32; 2],
}

/// A factor's leaf in a leaf map. Two bytes: a tree of depth 16 (the deepest trained) has
/// 65 536 leaves, and the maps are a training set's largest arrays after its inputs.
pub type LeafIndex = u16;

/// The most leaves a tree may have for its leaf maps.
pub const MAX_LEAVES: usize = LeafIndex::MAX as usize + 1;

/// The leaf maps of all `trees` (one per factor type), padding the channels once.
///
/// Row by row, every tree in turn: the tests of a row read the rows within the largest offset
/// of it, in every channel, and those stay in cache across the trees (tree by tree, every tree
/// streamed all channels again and the walk waited on memory).
pub fn leaf_maps(trees: &[Tree], channels: &[Plane]) -> Vec<Vec<LeafIndex>> {
    use rayon::prelude::*;
    let padded = PaddedChannels::new(channels, PaddedChannels::pad_for(trees));
    let flat: Vec<FlatTree> = trees.iter().map(|t| t.flatten(&padded)).collect();
    let (w, h) = (padded.width, padded.height);
    let mut out: Vec<Vec<LeafIndex>> = trees.iter().map(|_| vec![0; w * h]).collect();
    // Each task writes one row of every map: disjoint ranges of the buffers.
    struct Rows(Vec<*mut LeafIndex>);
    // SAFETY: the pointers are only used to write disjoint rows (one task per row).
    unsafe impl Sync for Rows {}
    let rows = Rows(out.iter_mut().map(|m| m.as_mut_ptr()).collect());
    let rows = &rows;
    (0..h).into_par_iter().for_each_init(
        || vec![0u32; w],
        |nodes, y| {
            for (f, &ptr) in flat.iter().zip(&rows.0) {
                // SAFETY: row y of a w·h buffer, written by this task only.
                let row = unsafe { std::slice::from_raw_parts_mut(ptr.add(y * w), w) };
                f.walk_row(&padded, y, nodes, row);
            }
        },
    );
    out
}

/// A tree flattened for [`FlatTree::walk_row`], checked against the padded channels it reads.
struct FlatTree {
    nodes: Vec<FlatNode>,
    /// Leaf index of each node (of the leaves).
    leaf_of: Vec<LeafIndex>,
    depth: usize,
}

impl FlatTree {
    /// Leaf indices of row y into `row`, `depth` level-synchronous passes with no branch on the
    /// data (a leaf steps to itself), so the CPU overlaps the loads of the row's independent
    /// traversals. `at` holds each pixel's node on the way (a row long).
    fn walk_row(&self, padded: &PaddedChannels, y: usize, at: &mut [u32], row: &mut [LeafIndex]) {
        let base = ((y + padded.pad) * padded.stride + padded.pad) as isize;
        let (nodes, values) = (self.nodes.as_ptr(), padded.data.as_ptr());
        let at = &mut at[..row.len()];
        at.fill(0);
        for _ in 0..self.depth {
            for (x, c) in at.iter_mut().enumerate() {
                // SAFETY: every node index is the root (0) or a child index, all checked in
                // `flatten` to be in range. The pixel's padded index plus a node's offset stays
                // inside the node's channel plane: the offsets are at most `pad` in each
                // direction and the plane lies inside `data` (both checked in `flatten`).
                unsafe {
                    let n = &*nodes.add(*c as usize);
                    let p = base + x as isize;
                    let a = *values.offset(p + n.off1);
                    let b = f32::from_bits((*values.offset(p + n.off2)).to_bits() & n.diff_mask);
                    *c = n.children[((a - b) < n.threshold) as usize];
                }
            }
        }
        for (leaf, &c) in row.iter_mut().zip(at.iter()) {
            *leaf = self.leaf_of[c as usize];
        }
    }
}

/// One factor type's tree and its leaf parameters (leaves × param_dim, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Tree {
    pub nodes: Vec<Node>,
    pub params: Vec<f32>,
    pub param_dim: usize,
}

impl Tree {
    pub fn new(initial: Vec<f32>) -> Tree {
        Tree {
            nodes: vec![Node::Leaf(0)],
            param_dim: initial.len(),
            params: initial,
        }
    }

    pub fn leaves(&self) -> usize {
        self.params.len() / self.param_dim
    }

    pub fn depth(&self) -> usize {
        fn d(nodes: &[Node], i: usize) -> usize {
            match &nodes[i] {
                Node::Leaf(_) => 0,
                Node::Split { left, right, .. } => {
                    1 + d(nodes, *left as usize).max(d(nodes, *right as usize))
                }
            }
        }
        d(&self.nodes, 0)
    }

    /// Leaf index of the factor anchored at (x, y).
    #[inline]
    pub fn leaf_at(&self, channels: &[Plane], x: usize, y: usize) -> u32 {
        let mut i = 0usize;
        loop {
            match &self.nodes[i] {
                Node::Leaf(l) => return *l,
                Node::Split { test, left, right } => {
                    i = if test.goes_left(channels, x, y) {
                        *left as usize
                    } else {
                        *right as usize
                    };
                }
            }
        }
    }

    /// The largest |offset| component of any split test.
    pub fn max_offset(&self) -> usize {
        let reach = |o: (i8, i8)| o.0.unsigned_abs().max(o.1.unsigned_abs()) as usize;
        self.nodes
            .iter()
            .map(|n| match n {
                Node::Leaf(_) => 0,
                Node::Split { test, .. } => reach(test.o1).max(test.o2.map_or(0, reach)),
            })
            .max()
            .unwrap_or(0)
    }

    /// Leaf index of every pixel.
    pub fn leaf_map(&self, channels: &[Plane]) -> Vec<LeafIndex> {
        self.leaf_map_padded(&PaddedChannels::new(channels, self.max_offset()))
    }

    /// Leaf index of every pixel, from channels padded by at least [`Tree::max_offset`]; rows
    /// run in parallel. Hot at inference (13 trees × stages × pixels): see [`leaf_maps`].
    pub fn leaf_map_padded(&self, padded: &PaddedChannels) -> Vec<LeafIndex> {
        use rayon::prelude::*;
        let flat = self.flatten(padded);
        let (w, h) = (padded.width, padded.height);
        let mut out = vec![0; w * h];
        out.par_chunks_mut(w.max(1)).enumerate().for_each_init(
            || vec![0u32; w],
            |at, (y, row)| flat.walk_row(padded, y, at, row),
        );
        debug_assert_eq!(h * w, out.len());
        out
    }

    /// The nodes flattened with offsets linearised for the padded channels, checked so that
    /// [`FlatTree::walk_row`] reads inside them.
    fn flatten(&self, padded: &PaddedChannels) -> FlatTree {
        assert!(
            padded.pad >= self.max_offset(),
            "channels padded too little"
        );
        let stride = padded.stride as isize;
        let plane = (padded.stride * (padded.height + 2 * padded.pad)) as isize;
        let linear =
            |ch: u16, o: (i8, i8)| ch as isize * plane + o.1 as isize * stride + o.0 as isize;
        assert!(
            self.leaves() <= MAX_LEAVES,
            "a tree's leaves fit its leaf maps"
        );
        let mut leaf_of: Vec<LeafIndex> = vec![0; self.nodes.len()];
        let nodes: Vec<FlatNode> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| match n {
                Node::Leaf(l) => {
                    leaf_of[i] = *l as LeafIndex;
                    FlatNode {
                        children: [i as u32; 2],
                        ..FlatNode::default()
                    }
                }
                Node::Split { test, left, right } => FlatNode {
                    off1: linear(test.channel, test.o1),
                    off2: linear(test.channel, test.o2.unwrap_or(test.o1)),
                    diff_mask: if test.o2.is_some() { u32::MAX } else { 0 },
                    threshold: test.threshold,
                    children: [*right, *left],
                },
            })
            .collect();
        assert!(
            self.nodes.iter().all(|n| match n {
                Node::Leaf(_) => true,
                Node::Split { test, .. } =>
                    (test.channel as isize + 1) * plane <= padded.data.len() as isize,
            }),
            "a split test reads a channel the inputs do not have"
        );
        assert!(
            !nodes.is_empty()
                && nodes
                    .iter()
                    .all(|n| n.children.iter().all(|&c| (c as usize) < nodes.len())),
            "a split points past the tree's nodes"
        );
        FlatTree {
            nodes,
            leaf_of,
            depth: self.depth(),
        }
    }

    /// Split leaf `leaf` by `test`: the left child keeps the index, the right child gets a new
    /// one; both inherit the parent's parameters (so the loss does not change). Returns the
    /// right child's leaf index.
    pub fn split_leaf(&mut self, leaf: u32, test: SplitTest) -> u32 {
        let node = self
            .nodes
            .iter()
            .position(|n| *n == Node::Leaf(leaf))
            .expect("leaf exists");
        let right_leaf = self.leaves() as u32;
        let pd = self.param_dim;
        let parent: Vec<f32> = self.params[leaf as usize * pd..][..pd].to_vec();
        self.params.extend(parent);
        let l = self.nodes.len() as u32;
        self.nodes.push(Node::Leaf(leaf));
        self.nodes.push(Node::Leaf(right_leaf));
        self.nodes[node] = Node::Split {
            test,
            left: l,
            right: l + 1,
        };
        right_leaf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_routes_pixels_and_inherits_parameters() {
        let ch = vec![Plane::from_fn(8, 4, |x, _| x as f32)];
        let mut t = Tree::new(vec![1.0, 2.0]);
        let test = SplitTest {
            channel: 0,
            o1: (0, 0),
            o2: None,
            threshold: 3.5,
        };
        let right = t.split_leaf(0, test);
        assert_eq!(right, 1);
        assert_eq!(t.params, vec![1.0, 2.0, 1.0, 2.0]);
        let map = t.leaf_map(&ch);
        assert_eq!(&map[..8], &[0, 0, 0, 0, 1, 1, 1, 1]);
        assert_eq!(t.depth(), 1);
        // Offsets clamp at the border: x = 7 looking +3 sees x = 7.
        let edge = SplitTest {
            channel: 0,
            o1: (3, 0),
            o2: Some((-10, 0)),
            threshold: 0.0,
        };
        assert_eq!(edge.value(&ch, 7, 0), 7.0);
    }

    #[test]
    fn padded_branch_free_leaf_map_matches_the_clamped_walk() {
        // An uneven tree of single and difference tests with offsets reaching past the border.
        let (w, h) = (23, 17);
        let chans: Vec<Plane> = (0..3)
            .map(|c| Plane::from_fn(w, h, |x, y| ((x * 7 + y * 13 + c * 5) % 11) as f32))
            .collect();
        let mut t = Tree::new(vec![0.0]);
        let mut state = 1u32;
        let mut next = |m: u32| {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (state >> 16) % m
        };
        for _ in 0..40 {
            let leaf = next(t.leaves() as u32);
            let o1 = (next(21) as i8 - 10, next(21) as i8 - 10);
            let o2 = (next(2) == 0).then(|| (next(21) as i8 - 10, next(21) as i8 - 10));
            let test = SplitTest {
                channel: next(3) as u16,
                o1,
                o2,
                threshold: next(11) as f32 - if o2.is_some() { 5.0 } else { 0.5 },
            };
            t.split_leaf(leaf, test);
        }
        assert!(t.depth() >= 5 && t.max_offset() <= 10);
        let map = t.leaf_map(&chans);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(map[y * w + x] as u32, t.leaf_at(&chans, x, y), "({x}, {y})");
            }
        }
        // Padding more than needed changes nothing.
        assert_eq!(t.leaf_map_padded(&PaddedChannels::new(&chans, 30)), map);
        // All trees row by row give each tree's own map.
        let shallow = Tree::new(vec![0.0]);
        assert_eq!(
            leaf_maps(&[t.clone(), shallow.clone(), t.clone()], &chans),
            vec![map.clone(), shallow.leaf_map(&chans), map]
        );
    }
}
