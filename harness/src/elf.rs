//! Footprint of a firmware ELF: flash (everything loaded into the code region: vector
//! table, `.text`, `.rodata`, the `.data` initialisers) and static RAM (`.data`, `.bss`,
//! `.uninit`), and the symbols of the panic machinery that survived linking.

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
}

/// Reads an ELF's footprint. RAM starts at `0x2000_0000` on the mps2-an386.
pub fn footprint(path: &Path) -> Result<Footprint, String> {
    let data = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let file = object::File::parse(&*data).map_err(|e| format!("{}: {e}", path.display()))?;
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
    f.panic_symbols.sort();
    f.panic_symbols.dedup();
    Ok(f)
}
