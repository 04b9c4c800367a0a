//! `include/dpx_edge.h` is what cbindgen makes of `src/lib.rs` today; with
//! `DPX_BLESS=1` the test writes it instead.

use std::path::Path;

#[test]
fn the_header_is_generated() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen reads src/lib.rs")
        .write(&mut generated);
    let header = crate_dir.join("include/dpx_edge.h");
    if std::env::var_os("DPX_BLESS").is_some() {
        std::fs::write(&header, &generated).unwrap();
    }
    let committed = std::fs::read(&header).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is stale: run DPX_BLESS=1 cargo test -p dpx-edge-c --test header",
        header.display()
    );
}
