//! The harness's layers (lib.rs) import only the layers below them:
//! `cli → experiments → report → hil → sim → link`.

use std::path::Path;

const LAYERS: [&str; 6] = ["cli", "experiments", "report", "hil", "sim", "link"];

fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_layer_imports_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut checked = 0;
    for (i, layer) in LAYERS.iter().enumerate() {
        let mut files = Vec::new();
        sources(&src.join(layer), &mut files);
        assert!(!files.is_empty(), "layer {layer} has no sources");
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for above in &LAYERS[..i] {
                let path = format!("crate::{above}");
                // `crate::hil::…`, `crate::hil;`, `crate::hil,` — not `crate::hilbert`.
                let uses = text.match_indices(&path).any(|(at, _)| {
                    !text[at + path.len()..].starts_with(|c: char| c.is_alphanumeric() || c == '_')
                });
                assert!(
                    !uses,
                    "{} (layer {layer}) uses {path}, a layer above it",
                    f.display()
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked} files");
}
