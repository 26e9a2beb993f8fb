//! Footprint of a firmware ELF: flash (everything loaded into the code region: vector
//! table, `.text`, `.rodata`, the `.data` initialisers) and static RAM (`.data`, `.bss`,
//! `.uninit`), and the symbols of the panic machinery that survived linking.

use crate::Error;
use object::{Object, ObjectSection, ObjectSymbol, SectionKind};
use serde::Serialize;
use std::path::Path;

/// Sizes in bytes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Footprint {
    /// Bytes stored in flash.
    pub flash: usize,
    /// Bytes of RAM reserved statically.
    pub static_ram: usize,
    /// Per section: name, address, size.
    pub sections: Vec<(String, u64, u64)>,
    /// Symbols whose names contain `panic` (after LTO and `--gc-sections`; empty means no
    /// code path can reach the panic handler).
    pub panic_symbols: Vec<String>,
    /// The stack's top (`_stack_start`) is at or below every static RAM section: flip-link's
    /// layout, where an overflow runs off the start of RAM and faults instead of
    /// overwriting the node's statics (`false`: the default layout, stack at the end of RAM
    /// growing down into `.bss`).
    pub stack_below_statics: bool,
}

/// Reads an ELF's footprint. RAM starts at `0x2000_0000` on the mps2-an386.
pub fn footprint(path: &Path) -> Result<Footprint, Error> {
    let data = std::fs::read(path).map_err(|e| Error::file(path, e))?;
    let file = object::File::parse(&*data).map_err(|e| Error::file(path, e))?;
    let mut f = Footprint::default();
    for s in file.sections() {
        let name = s.name().unwrap_or("?").to_string();
        let (addr, size) = (s.address(), s.size());
        let loaded = matches!(
            s.kind(),
            SectionKind::Text
                | SectionKind::Data
                | SectionKind::ReadOnlyData
                | SectionKind::ReadOnlyString
        );
        let zero_init = matches!(s.kind(), SectionKind::UninitializedData);
        if !(loaded || zero_init) || size == 0 {
            continue;
        }
        let in_ram = addr >= 0x2000_0000;
        if in_ram {
            f.static_ram += size as usize;
        }
        // Loaded sections are in flash; `.data` is loaded from flash and copied to RAM.
        if loaded {
            f.flash += size as usize;
        }
        f.sections.push((name, addr, size));
    }
    f.panic_symbols = file
        .symbols()
        .filter_map(|s| s.name().ok().map(str::to_string))
        .filter(|n| n.contains("panic"))
        .collect();
    let stack_top = file
        .symbols()
        .find(|s| s.name() == Ok("_stack_start"))
        .map(|s| s.address());
    let lowest_static = f
        .sections
        .iter()
        .filter(|(_, addr, _)| *addr >= 0x2000_0000)
        .map(|(_, addr, _)| *addr)
        .min();
    f.stack_below_statics = match (stack_top, lowest_static) {
        (Some(top), Some(low)) => top <= low,
        // No static RAM: nothing to overwrite.
        (Some(_), None) => true,
        (None, _) => false,
    };
    f.panic_symbols.sort();
    f.panic_symbols.dedup();
    Ok(f)
}
