//! Just enough SPIR-V reflection to check host mirrors against the compiled shaders: the byte
//! offset of every member of a named block, and the total size of a push-constant block.
//! Used by the layout tests; reads the modules embedded at build time.

use std::collections::HashMap;

const OP_NAME: u32 = 5;
const OP_MEMBER_NAME: u32 = 6;
const OP_MEMBER_DECORATE: u32 = 72;
const DECORATION_OFFSET: u32 = 35;

fn string_at(words: &[u32]) -> String {
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).take_while(|&b| b != 0).collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// (member name, byte offset) of each member of the struct type named `block`, in member order.
/// `None` if the module has no such type (or it was stripped of names).
pub fn block_offsets(spirv: &[u32], block: &str) -> Option<Vec<(String, u32)>> {
    if spirv.len() < 5 {
        return None;
    }
    let mut names: HashMap<u32, String> = HashMap::new();
    let mut member_names: HashMap<(u32, u32), String> = HashMap::new();
    let mut offsets: HashMap<(u32, u32), u32> = HashMap::new();
    let mut i = 5;
    while i < spirv.len() {
        let count = (spirv[i] >> 16) as usize;
        let op = spirv[i] & 0xffff;
        if count == 0 || i + count > spirv.len() {
            return None;
        }
        let ins = &spirv[i..i + count];
        match op {
            OP_NAME if count >= 3 => {
                names.insert(ins[1], string_at(&ins[2..]));
            }
            OP_MEMBER_NAME if count >= 4 => {
                member_names.insert((ins[1], ins[2]), string_at(&ins[3..]));
            }
            OP_MEMBER_DECORATE if count >= 5 && ins[3] == DECORATION_OFFSET => {
                offsets.insert((ins[1], ins[2]), ins[4]);
            }
            _ => {}
        }
        i += count;
    }
    // A struct used both in a buffer and as a local value appears as two types of one name;
    // only the buffer's has offsets.
    let id = names
        .iter()
        .filter(|(_, n)| n.as_str() == block)
        .map(|(id, _)| *id)
        .max_by_key(|id| (offsets.keys().filter(|(t, _)| t == id).count(), std::cmp::Reverse(*id)))?;
    let mut members: Vec<(u32, String, u32)> = offsets
        .iter()
        .filter(|((t, _), _)| *t == id)
        .map(|((_, m), off)| (*m, member_names.get(&(id, *m)).cloned().unwrap_or_default(), *off))
        .collect();
    members.sort();
    Some(members.into_iter().map(|(_, n, o)| (n, o)).collect())
}
