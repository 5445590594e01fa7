//! Same as `cargo xtask bench uno`, without building xtask:
//! `VLN_DATA_DIR=../shared/data cargo run --release -p obvln-uno --example bench_uno [runs]`.
fn main() {
    let Some(dir) = obvln_io::data_dir() else {
        eprintln!("set {}", obvln_io::DATA_DIR_ENV);
        std::process::exit(2);
    };
    let runs = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    match obvln_uno::bench(&dir, runs, obvln_uno::Fidelity::Reference) {
        Ok(r) => print!("{r}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
