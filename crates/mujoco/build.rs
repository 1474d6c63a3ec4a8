//! With the `engine` feature, this crate's own tests find MuJoCo's shared
//! library where `MUJOCO_DYNAMIC_LINK_DIR` points (an rpath), without `LD_LIBRARY_PATH`.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_ENGINE").is_some()
        && let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
    {
        println!("cargo::rustc-link-arg-tests=-Wl,-rpath,{dir}");
    }
}
