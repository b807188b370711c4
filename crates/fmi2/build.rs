//! Compiles the C shim that turns the FMU's printf-style, variadic logger
//! calls into formatted strings for Rust (stable Rust cannot define C-variadic
//! functions).
fn main() {
    println!("cargo:rerun-if-changed=csrc/logger_shim.c");
    cc::Build::new()
        .file("csrc/logger_shim.c")
        .warnings(true)
        .compile("fmi2_logger_shim");
}
