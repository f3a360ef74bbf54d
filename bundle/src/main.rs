//! Bundle assembly lands with the OFX issue (issue 4).
fn main() {
    eprintln!("bundle: the OFX bundle is not assembled yet (see issue 4)");
    std::process::exit(2);
}
