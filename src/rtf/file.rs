//! The model file: magic, format version, a JSON header with the full configuration (the
//! likelihood and edge settings too), a little-endian f32 payload (tree nodes and leaf
//! parameters), and a CRC32 of everything before it.
//!
//! Layout: `MAGIC` (8) · version u32 · header length u32 · header JSON · payload length u64 ·
//! payload · crc32 u32. A node is 9 f32: kind (0 leaf, 1 threshold, 2 difference), then for a
//! leaf its index, for a split channel, o1.x, o1.y, o2.x, o2.y, τ, left, right.

use serde::{Deserialize, Serialize};

use super::config::RtfConfig;
use super::data::{basis_map_count, channel_count};
use super::factors::FactorLayout;
use super::tree::{Node, SplitTest, Tree};
use super::{Model, Stage};

pub const MAGIC: &[u8; 8] = b"DMERTF\r\n";
pub const FORMAT_VERSION: u32 = 1;
const NODE_F32S: usize = 9;

#[derive(Serialize, Deserialize)]
struct Header {
    config: RtfConfig,
    /// Per stage, per factor type: (nodes, leaves).
    shapes: Vec<Vec<(usize, usize)>>,
}

pub fn encode(model: &Model) -> Vec<u8> {
    let header = Header {
        config: model.config.clone(),
        shapes: model
            .stages
            .iter()
            .map(|s| {
                s.trees
                    .iter()
                    .map(|t| (t.nodes.len(), t.leaves()))
                    .collect()
            })
            .collect(),
    };
    let json = serde_json::to_vec(&header).expect("config serialises");
    let mut payload: Vec<f32> = Vec::new();
    for stage in &model.stages {
        for tree in &stage.trees {
            for node in &tree.nodes {
                let row: [f32; NODE_F32S] = match node {
                    Node::Leaf(l) => [0.0, *l as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    Node::Split { test, left, right } => {
                        let o2 = test.o2.unwrap_or((0, 0));
                        [
                            if test.o2.is_some() { 2.0 } else { 1.0 },
                            test.channel as f32,
                            test.o1.0 as f32,
                            test.o1.1 as f32,
                            o2.0 as f32,
                            o2.1 as f32,
                            test.threshold,
                            *left as f32,
                            *right as f32,
                        ]
                    }
                };
                payload.extend(row);
            }
            payload.extend(&tree.params);
        }
    }
    let mut out = Vec::with_capacity(24 + json.len() + 4 * payload.len());
    out.extend(MAGIC);
    out.extend(FORMAT_VERSION.to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(&json);
    out.extend(((4 * payload.len()) as u64).to_le_bytes());
    for v in payload {
        out.extend(v.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend(crc.to_le_bytes());
    out
}

/// Decode a model file; the error says what is wrong (the caller adds the path).
pub fn decode(bytes: &[u8]) -> Result<Model, String> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err("not a dme RTF model (wrong magic bytes)".into());
    }
    let take = |pos: &mut usize, n: usize| -> Result<&[u8], String> {
        let s = pos
            .checked_add(n)
            .and_then(|end| bytes.get(*pos..end))
            .ok_or_else(|| "truncated model file".to_string())?;
        *pos += n;
        Ok(s)
    };
    let mut pos = 8;
    let version = u32::from_le_bytes(take(&mut pos, 4)?.try_into().unwrap());
    if version != FORMAT_VERSION {
        return Err(format!(
            "model format version {version} (this dme reads version {FORMAT_VERSION})"
        ));
    }
    let hlen = u32::from_le_bytes(take(&mut pos, 4)?.try_into().unwrap()) as usize;
    let json = take(&mut pos, hlen)?;
    let plen = u64::from_le_bytes(take(&mut pos, 8)?.try_into().unwrap()) as usize;
    let payload = take(&mut pos, plen)?;
    let crc_pos = pos;
    let crc = u32::from_le_bytes(take(&mut pos, 4)?.try_into().unwrap());
    if pos != bytes.len() {
        return Err("trailing bytes after the model".into());
    }
    if crc32fast::hash(&bytes[..crc_pos]) != crc {
        return Err("checksum mismatch: the model file is corrupt".into());
    }
    let header: Header =
        serde_json::from_slice(json).map_err(|e| format!("invalid model header: {e}"))?;
    header.config.validate().map_err(|e| e.to_string())?;
    if !plen.is_multiple_of(4) {
        return Err("payload is not a whole number of f32".into());
    }
    let floats: Vec<f32> = payload
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let cfg = header.config;
    if header.shapes.len() != cfg.stages {
        return Err(format!(
            "{} stages, the configuration says {}",
            header.shapes.len(),
            cfg.stages
        ));
    }
    let mut at = 0usize;
    let mut stages = Vec::new();
    for (m, shape) in header.shapes.iter().enumerate() {
        let layout = FactorLayout::new(cfg.connectivity, basis_map_count(&cfg, m));
        let channels = channel_count(&cfg, m);
        if shape.len() != layout.types() {
            return Err(format!(
                "stage {m}: {} trees for {} factor types",
                shape.len(),
                layout.types()
            ));
        }
        let mut trees = Vec::new();
        for (t, &(nodes, leaves)) in shape.iter().enumerate() {
            if leaves > super::tree::MAX_LEAVES {
                return Err(format!(
                    "stage {m}, type {t}: {leaves} leaves, more than {}",
                    super::tree::MAX_LEAVES
                ));
            }
            let pd = layout.param_dim(t);
            let need = nodes
                .checked_mul(NODE_F32S)
                .and_then(|n| n.checked_add(leaves.checked_mul(pd)?))
                .ok_or("absurd tree size")?;
            let chunk = floats
                .get(at..at + need)
                .ok_or("payload shorter than the header says")?;
            at += need;
            let mut tree_nodes = Vec::with_capacity(nodes);
            for row in chunk[..nodes * NODE_F32S].chunks_exact(NODE_F32S) {
                tree_nodes.push(decode_node(row, nodes, leaves, channels)?);
            }
            let params = chunk[nodes * NODE_F32S..].to_vec();
            if params.iter().any(|v| !v.is_finite()) || nodes == 0 || leaves == 0 {
                return Err(format!("stage {m}, type {t}: invalid tree"));
            }
            trees.push(Tree {
                nodes: tree_nodes,
                params,
                param_dim: pd,
            });
        }
        check_reachable(&trees).map_err(|e| format!("stage {m}: {e}"))?;
        stages.push(Stage { trees });
    }
    if at != floats.len() {
        return Err("payload longer than the header says".into());
    }
    Ok(Model {
        config: cfg,
        stages,
    })
}

fn decode_node(row: &[f32], nodes: usize, leaves: usize, channels: usize) -> Result<Node, String> {
    let int = |v: f32, max: usize| -> Result<u32, String> {
        if v >= 0.0 && v.fract() == 0.0 && (v as usize) < max {
            Ok(v as u32)
        } else {
            Err(format!("tree index {v} out of range"))
        }
    };
    let off = |v: f32| -> Result<i8, String> {
        if v.fract() == 0.0 && (-10.0..=10.0).contains(&v) {
            Ok(v as i8)
        } else {
            Err(format!("split offset {v} out of range"))
        }
    };
    match row[0] as i32 {
        0 => Ok(Node::Leaf(int(row[1], leaves)?)),
        k @ (1 | 2) => Ok(Node::Split {
            test: SplitTest {
                channel: int(row[1], channels)? as u16,
                o1: (off(row[2])?, off(row[3])?),
                o2: if k == 2 {
                    Some((off(row[4])?, off(row[5])?))
                } else {
                    None
                },
                threshold: row[6],
            },
            left: int(row[7], nodes)?,
            right: int(row[8], nodes)?,
        }),
        _ => Err(format!("unknown node kind {}", row[0])),
    }
}

/// Children must come after their parent (no cycles), so evaluation always terminates.
fn check_reachable(trees: &[Tree]) -> Result<(), String> {
    for tree in trees {
        for (i, n) in tree.nodes.iter().enumerate() {
            if let Node::Split { left, right, .. } = n {
                if (*left as usize) <= i || (*right as usize) <= i {
                    return Err("tree nodes out of order".into());
                }
            }
        }
    }
    Ok(())
}
