//! Link flags of the FMU library.
fn main() {
    // Importers dlclose the FMU after FreeInstance, possibly while a thread it used still holds Rust thread-local
    // destructors registered by std; keeping the image mapped (`-z nodelete`) makes unloading always safe.
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-z,nodelete");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
