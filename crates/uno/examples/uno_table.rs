//! Table 1 for one fidelity without building xtask:
//! `VLN_DATA_DIR=../shared/data cargo run -p obvln-uno --example uno_table [reference|paper]`.
fn main() {
    let Some(dir) = obvln_io::data_dir() else {
        eprintln!("set {}", obvln_io::DATA_DIR_ENV);
        std::process::exit(2);
    };
    let fidelity: obvln_uno::Fidelity = match std::env::args()
        .nth(1)
        .unwrap_or("reference".into())
        .parse()
    {
        Ok(f) => f,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let run = || -> Result<(), obvln_uno::UnoError> {
        let input = obvln_uno::UnoInput::load(&dir)?;
        let stats: Result<Vec<_>, _> = (1..=3)
            .map(|n| {
                obvln_uno::generate(&input, n, fidelity).map(|s| obvln_uno::block_stats(&input, &s))
            })
            .collect();
        print!("{fidelity:?}\n{}", obvln_uno::table1(&stats?));
        Ok(())
    };
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
