//! Regression trees over split tests on the input channels (SPEC §5).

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

/// A node flattened for fast evaluation at one image width.
#[derive(Clone, Copy, Default)]
struct FlatNode {
    /// Leaf index, or `u32::MAX` for a split.
    leaf: u32,
    channel: u32,
    off1: isize,
    off2: isize,
    o1: (i8, i8),
    o2: (i8, i8),
    diff: bool,
    threshold: f32,
    /// [right, left]: indexed by `value < threshold`.
    children: [u32; 2],
}

/// Leaf of a border pixel: offsets clamped into the image.
fn flat_leaf_clamped(
    flat: &[FlatNode],
    data: &[&[f32]],
    w: usize,
    h: usize,
    x: usize,
    y: usize,
) -> u32 {
    let at = |ch: &[f32], o: (i8, i8)| {
        let xx = (x as isize + o.0 as isize).clamp(0, w as isize - 1) as usize;
        let yy = (y as isize + o.1 as isize).clamp(0, h as isize - 1) as usize;
        ch[yy * w + xx]
    };
    let mut i = 0usize;
    loop {
        let n = &flat[i];
        if n.leaf != u32::MAX {
            return n.leaf;
        }
        let ch = data[n.channel as usize];
        let mut v = at(ch, n.o1);
        if n.diff {
            v -= at(ch, n.o2);
        }
        i = n.children[(v < n.threshold) as usize] as usize;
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

    /// Leaf index of every pixel. Hot at inference (13 trees × stages × pixels): nodes are
    /// flattened with offsets linearised for this width, interior pixels skip the border
    /// clamp, the child is picked without a branch, and rows run in parallel.
    pub fn leaf_map(&self, channels: &[Plane]) -> Vec<u32> {
        use rayon::prelude::*;
        let (w, h) = (channels[0].width, channels[0].height);
        let flat: Vec<FlatNode> = self
            .nodes
            .iter()
            .map(|n| match n {
                Node::Leaf(l) => FlatNode {
                    leaf: *l,
                    ..FlatNode::default()
                },
                Node::Split { test, left, right } => FlatNode {
                    leaf: u32::MAX,
                    channel: test.channel as u32,
                    off1: test.o1.1 as isize * w as isize + test.o1.0 as isize,
                    off2: test
                        .o2
                        .map_or(0, |o| o.1 as isize * w as isize + o.0 as isize),
                    o1: test.o1,
                    o2: test.o2.unwrap_or((0, 0)),
                    diff: test.o2.is_some(),
                    threshold: test.threshold,
                    children: [*right, *left],
                },
            })
            .collect();
        let data: Vec<&[f32]> = channels.iter().map(|c| c.data.as_slice()).collect();
        let mut out = vec![0u32; w * h];
        const M: usize = 10; // the largest split offset
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                if y >= M && y + M < h && w > 2 * M {
                    // Level-synchronous over the row's interior: independent pixels per pass let
                    // the CPU overlap the channel loads of many traversals.
                    let (x0, x1) = (M, w - M);
                    let mut cur = vec![0u32; x1 - x0];
                    let base = (y * w) as isize;
                    let mut active = true;
                    while active {
                        active = false;
                        for (k, c) in cur.iter_mut().enumerate() {
                            let n = &flat[*c as usize];
                            if n.leaf != u32::MAX {
                                continue;
                            }
                            active = true;
                            let p = base + (x0 + k) as isize;
                            let ch = data[n.channel as usize];
                            let mut v = ch[(p + n.off1) as usize];
                            if n.diff {
                                v -= ch[(p + n.off2) as usize];
                            }
                            *c = n.children[(v < n.threshold) as usize];
                        }
                    }
                    for (o, c) in row[x0..x1].iter_mut().zip(&cur) {
                        *o = flat[*c as usize].leaf;
                    }
                    for x in (0..x0).chain(x1..w) {
                        row[x] = flat_leaf_clamped(&flat, &data, w, h, x, y);
                    }
                } else {
                    for (x, o) in row.iter_mut().enumerate() {
                        *o = flat_leaf_clamped(&flat, &data, w, h, x, y);
                    }
                }
            });
        out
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
}
