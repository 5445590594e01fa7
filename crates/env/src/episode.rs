//! Episodes from annotations: the R2R episode of an instruction and its R2R-UNO obstructed copies
//! (`construct_instrs` and the `_{x}_{k}` copies of ObstructedVLN's `r2r/data_utils.py`).

use obvln_data::annotations::{BlockEntry, InstructionItem};

use crate::{Episode, Fidelity};

/// The unobstructed episode of an instruction (`_0_0` copy in evaluation).
pub fn r2r_episode(it: &InstructionItem, instr_id: String) -> Episode {
    Episode {
        instr_id,
        scan: it.scan.clone(),
        path_id: it.path_id.to_string(),
        heading: it.heading,
        instr_encoding: it.instr_encoding.clone(),
        path: it.path.clone(),
        gt_path: it.path.clone(),
        r2r_path: it.path.clone(),
        endpoint: it.path.last().cloned().unwrap_or_default(),
        blocked: Vec::new(),
    }
}

/// The obstructed copy `"{instr_id}_{x}_{k}"`. `reference`: teacher path = `new_path` (released);
/// `paper`: the walkable `detailed_path` (loops erased), which ends at the R2R goal.
pub fn block_episode(
    it: &InstructionItem,
    x: usize,
    k: usize,
    e: &BlockEntry,
    fidelity: Fidelity,
) -> Episode {
    let path = match fidelity {
        Fidelity::Reference => e.new_path.clone(),
        Fidelity::Paper => loop_erase(&e.detailed_path),
    };
    Episode {
        instr_id: format!("{}_{x}_{k}", it.instr_id),
        scan: it.scan.clone(),
        path_id: it.path_id.to_string(),
        heading: it.heading,
        instr_encoding: it.instr_encoding.clone(),
        path,
        gt_path: e.detailed_path.clone(),
        r2r_path: it.path.clone(),
        endpoint: it.path.last().cloned().unwrap_or_default(),
        blocked: e.blocked_edges.clone(),
    }
}

/// Removes loops from a walk (a revisited node cuts back to its first visit), so that teacher
/// forcing on a walkable detour path never targets an already visited node (fidelity "paper").
pub fn loop_erase(path: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for v in path {
        if let Some(i) = out.iter().position(|u| u == v) {
            out.truncate(i + 1);
        } else {
            out.push(v.clone());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn teacher_loop_erase() {
        assert_eq!(
            loop_erase(&s(&["A", "B", "C", "B", "D"])),
            s(&["A", "B", "D"])
        );
        assert_eq!(loop_erase(&s(&["A", "B"])), s(&["A", "B"]));
    }

    #[test]
    fn block_episode_fidelity() {
        let it = InstructionItem {
            instr_id: "7_0".into(),
            path_id: 7,
            instr_index: 0,
            scan: "s".into(),
            path: ["A", "B", "C", "D", "E"].map(String::from).to_vec(),
            heading: 0.0,
            instruction: String::new(),
            instr_encoding: vec![101, 102],
        };
        let e = BlockEntry {
            blocked_edges: vec![["C".into(), "D".into()]],
            new_path: ["A", "B", "C", "E"].map(String::from).to_vec(),
            original_path: it.path.clone(),
            detailed_path: ["A", "B", "C", "F", "G", "D", "E"]
                .map(String::from)
                .to_vec(),
        };
        let r = block_episode(&it, 1, 0, &e, Fidelity::Reference);
        assert_eq!(r.instr_id, "7_0_1_0");
        assert_eq!(r.path, e.new_path);
        assert_eq!(r.gt_path, e.detailed_path);
        assert_eq!(r.endpoint, "E");
        let p = block_episode(&it, 1, 0, &e, Fidelity::Paper);
        assert_eq!(p.path, e.detailed_path);
    }
}
