//! Compiles `rollout.c` twice: at `-O3` (the target's baseline instruction set) and at
//! `-O3 -march=native` (every instruction the build machine has), under two symbol names.

fn main() {
    println!("cargo:rerun-if-changed=rollout.c");
    for (name, native) in [("rollout_c_o3", false), ("rollout_c_native", true)] {
        let mut build = cc::Build::new();
        build
            .file("rollout.c")
            .opt_level(3)
            .define("ROLLOUT", name)
            .flag_if_supported("-std=c99");
        if native {
            build.flag_if_supported("-march=native");
        }
        build.compile(name);
    }
}
