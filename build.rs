//! Links Ipopt (the interior-point NLP solver the planner uses), found through pkg-config.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    // Only the shared libipopt is linked: it records its own dependencies (MUMPS, LAPACK, BLAS),
    // while ipopt.pc also lists them as -l flags whose unversioned .so links exist only when
    // their -dev packages happen to be installed (Debian's coinor-libipopt-dev does not pull
    // liblapack-dev in).
    match pkg_config::Config::new()
        .atleast_version("3.11")
        .cargo_metadata(false)
        .probe("ipopt")
    {
        Ok(lib) => {
            for dir in &lib.link_paths {
                println!("cargo:rustc-link-search=native={}", dir.display());
            }
            println!("cargo:rustc-link-lib=dylib=ipopt");
        }
        Err(e) => {
            eprintln!(
                "\n\ngeowind needs the Ipopt library (version ≥ 3.11) and pkg-config to build.\n\
                 Install them with:\n\n    apt-get install coinor-libipopt-dev pkg-config\n\n\
                 (or set PKG_CONFIG_PATH to the directory holding ipopt.pc).\n\
                 pkg-config said: {e}\n"
            );
            std::process::exit(1);
        }
    }
}
