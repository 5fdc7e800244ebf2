//! Finds PETSc and MPI, generates the raw bindings with bindgen and compiles the C shim.
//!
//! PETSc is located from `PETSC_DIR`/`PETSC_ARCH` when set, else from `pkg-config PETSc`; MPI's headers
//! from `pkg-config mpi`. A missing PETSc or libclang stops the build with one message naming the packages.

use std::env;
use std::path::{Path, PathBuf};

const INSTALL_HINT: &str = "install the system packages first:\n\
     \n    apt-get install -y petsc-dev libclang-dev pkg-config\n\n\
     or point PETSC_DIR (and PETSC_ARCH) at a PETSc build.";

struct Found {
    include: Vec<PathBuf>,
    lib_dirs: Vec<PathBuf>,
    libs: Vec<String>,
}

fn fail(what: &str) -> ! {
    eprintln!("\nerror: petsc-sys: {what}\n{INSTALL_HINT}\n");
    panic!("petsc-sys: {what}");
}

fn from_petsc_dir(dir: &Path) -> Found {
    let arch = env::var("PETSC_ARCH").unwrap_or_default();
    let root = if arch.is_empty() {
        dir.to_path_buf()
    } else {
        dir.join(&arch)
    };
    let header = [dir.join("include"), root.join("include")];
    if !header.iter().any(|d| d.join("petscksp.h").exists()) {
        fail(&format!(
            "PETSC_DIR={} has no include/petscksp.h",
            dir.display()
        ));
    }
    Found {
        include: header.to_vec(),
        lib_dirs: vec![root.join("lib")],
        libs: vec!["petsc".into()],
    }
}

fn from_pkg_config(name: &str) -> Option<Found> {
    let lib = pkg_config::Config::new()
        .cargo_metadata(false)
        .probe(name)
        .ok()?;
    Some(Found {
        include: lib.include_paths,
        lib_dirs: lib.link_paths,
        libs: lib.libs,
    })
}

fn main() {
    println!("cargo:rerun-if-env-changed=PETSC_DIR");
    println!("cargo:rerun-if-env-changed=PETSC_ARCH");
    println!("cargo:rerun-if-changed=wrapper.h");
    println!("cargo:rerun-if-changed=shim.h");
    println!("cargo:rerun-if-changed=shim.c");

    let petsc = match env::var("PETSC_DIR") {
        Ok(dir) if !dir.is_empty() => from_petsc_dir(Path::new(&dir)),
        _ => from_pkg_config("PETSc").unwrap_or_else(|| {
            fail("PETSc was not found (no PETSC_DIR, and `pkg-config PETSc` failed)")
        }),
    };
    let mpi = from_pkg_config("mpi")
        .or_else(|| from_pkg_config("ompi"))
        .unwrap_or_else(|| fail("MPI was not found (`pkg-config mpi` failed)"));

    let mut include = petsc.include.clone();
    include.extend(mpi.include.iter().cloned());
    // hypre's headers sit in their own folder on Debian; the shim reads its version from there.
    for extra in ["/usr/include/hypre"] {
        if Path::new(extra).join("HYPRE_config.h").exists() {
            include.push(PathBuf::from(extra));
        }
    }

    for dir in petsc.lib_dirs.iter().chain(mpi.lib_dirs.iter()) {
        println!("cargo:rustc-link-search=native={}", dir.display());
    }
    for lib in petsc.libs.iter().chain(mpi.libs.iter()) {
        println!("cargo:rustc-link-lib={lib}");
    }
    // Dependants (the softbed crate) read this as DEP_PETSC_LIBDIR to set an rpath.
    let libdir = env::join_paths(petsc.lib_dirs.iter().chain(mpi.lib_dirs.iter())).unwrap();
    println!("cargo:libdir={}", libdir.to_string_lossy());

    let mut shim = cc::Build::new();
    shim.file("shim.c").warnings(true);
    for dir in &include {
        shim.include(dir);
    }
    shim.compile("softbed_petsc_shim");

    let clang_args: Vec<String> = include
        .iter()
        .map(|d| format!("-I{}", d.display()))
        .collect();
    let generated = std::panic::catch_unwind(|| {
        bindgen::Builder::default()
            .header("wrapper.h")
            .clang_args(clang_args.iter())
            .allowlist_function("(Petsc|KSP|PC|Mat|Vec|IS|softbed_|MPI_Comm_size|MPI_Comm_rank).*")
            .allowlist_type("(Petsc|KSP|PC|Mat|Vec|IS|MPI_Comm|InsertMode|NormType).*")
            .allowlist_var("(PETSC_|KSP|PC|MAT|Mat|VEC).*")
            .blocklist_function(".*_Private")
            .default_enum_style(bindgen::EnumVariation::Consts)
            .prepend_enum_name(false)
            .layout_tests(false)
            .generate_comments(false)
            .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()))
            .generate()
    });
    let bindings = match generated {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => fail(&format!("bindgen could not read the PETSc headers: {e}")),
        Err(_) => fail("bindgen could not load libclang"),
    };
    let out = PathBuf::from(env::var("OUT_DIR").unwrap()).join("bindings.rs");
    bindings
        .write_to_file(&out)
        .unwrap_or_else(|e| fail(&format!("cannot write {}: {e}", out.display())));
}
