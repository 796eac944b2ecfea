//! The C header and the Python ctypes mirror are generated from `hatn_types::abi`: they must be
//! up to date in the repository (the `*_is_up_to_date` tests), and C, C++ and Python must see
//! in what is generated the layout rustc computed (the `*_sees_the_rust_layout` tests).
//!
//! `HATN_BLESS=1 cargo test -p hatn-types --test abi` rewrites the generated files.

#![allow(clippy::unwrap_used, clippy::expect_used)]

/// A SKIP line on the real stderr: libtest captures `eprintln!` of passing tests, and a skip
/// must be seen.
macro_rules! skip {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

use std::path::{Path, PathBuf};
use std::process::Command;

use hatn_types::abi::{self, Value};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn header_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("include/hatn_types.h")
}

fn wire_py_path() -> PathBuf {
    repo_root().join("client/python/hatn_client/_wire.py")
}

fn check_generated(path: &Path, want: &str) {
    if std::env::var_os("HATN_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, want).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let have = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        have == want,
        "{} is out of date with hatn-types: regenerate it with \
         `HATN_BLESS=1 cargo test -p hatn-types --test abi` and commit it",
        path.display()
    );
}

#[test]
fn c_header_is_up_to_date() {
    check_generated(&header_path(), &abi::c_header());
}

#[test]
fn python_mirror_is_up_to_date() {
    check_generated(&wire_py_path(), &abi::python_module());
}

fn tool_exists(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn scratch_dir(what: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hatn-abi-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A program that prints [`abi::layout_table`] as the C (or C++) compiler sees the header.
fn layout_program(cxx: bool) -> String {
    let mut p = String::from("#include <stdio.h>\n#include \"hatn_types.h\"\n\nint main(void) {\n");
    for s in abi::structs() {
        let n = s.c_name;
        p += &format!(
            "    printf(\"struct {} size %zu align %zu\\n\", sizeof({n}), (size_t)HATN_ALIGNOF({n}));\n",
            s.name
        );
        for f in &s.fields {
            p += &format!(
                "    printf(\"field {}.{f} offset %zu size %zu\\n\", offsetof({n}, {f}), sizeof((({n}*)0)->{f}));\n",
                s.name,
                f = f.name
            );
        }
        if s.type_name.is_some() {
            let name = if cxx {
                format!("{n}::IOX2_TYPE_NAME")
            } else {
                let mut m = String::new();
                for (i, ch) in s.name.chars().enumerate() {
                    if ch.is_ascii_uppercase() && i > 0 {
                        m.push('_');
                    }
                    m.push(ch.to_ascii_uppercase());
                }
                format!("HATN_{m}_TYPE_NAME")
            };
            p += &format!("    printf(\"type_name {} %s\\n\", {name});\n", s.name);
        }
    }
    for c in abi::constants() {
        if matches!(c.value, Value::Count(_) | Value::U32(_) | Value::Bit(_)) {
            p += &format!(
                "    printf(\"const {} %llu\\n\", (unsigned long long)HATN_{});\n",
                c.name, c.name
            );
        }
    }
    p += "    return 0;\n}\n";
    p
}

fn compiled_layout(compiler: &str, cxx: bool) -> Option<String> {
    if !tool_exists(compiler) {
        skip!("SKIP: {compiler} not found; the header's layout is not compiled-checked");
        return None;
    }
    // The header as generated now (c_header_is_up_to_date holds the committed one to it).
    let dir = scratch_dir(if cxx { "cxx" } else { "c" });
    std::fs::write(dir.join("hatn_types.h"), abi::c_header()).unwrap();
    let src = dir.join(if cxx { "layout.cpp" } else { "layout.c" });
    let exe = dir.join("layout");
    std::fs::write(&src, layout_program(cxx)).unwrap();
    let std = if cxx { "-std=c++17" } else { "-std=c11" };
    let out = Command::new(compiler)
        .args([std, "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(&dir)
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{compiler} rejects hatn_types.h: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe).output().unwrap();
    assert!(run.status.success());
    let _ = std::fs::remove_dir_all(&dir);
    Some(String::from_utf8(run.stdout).unwrap())
}

#[test]
fn c_sees_the_rust_layout() {
    if let Some(seen) = compiled_layout("gcc", false) {
        assert_eq!(seen, abi::layout_table(), "C layout differs from Rust");
    }
}

#[test]
fn cxx_sees_the_rust_layout() {
    if let Some(seen) = compiled_layout("g++", true) {
        assert_eq!(seen, abi::layout_table(), "C++ layout differs from Rust");
    }
}

/// Prints the layout table as ctypes sees `_wire.py` (loaded alone: no iceoryx2 needed).
const PY_LAYOUT: &str = r#"
import ctypes, importlib.util, sys
spec = importlib.util.spec_from_file_location("hatn_wire", sys.argv[1])
w = importlib.util.module_from_spec(spec)
spec.loader.exec_module(w)
for name in sys.argv[2].split(","):
    cls = getattr(w, name)
    print(f"struct {name} size {ctypes.sizeof(cls)} align {ctypes.alignment(cls)}")
    for field, _ in cls._fields_:
        d = getattr(cls, field)
        print(f"field {name}.{field} offset {d.offset} size {d.size}")
    if hasattr(cls, "type_name"):
        print(f"type_name {name} {cls.type_name()}")
for name in sys.argv[3].split(","):
    print(f"const {name} {getattr(w, name)}")
"#;

#[test]
fn python_sees_the_rust_layout() {
    if !tool_exists("python3") {
        skip!("SKIP: python3 not found; the Python mirror is not checked");
        return;
    }
    let structs: Vec<&str> = abi::structs().iter().map(|s| s.name).collect();
    let consts: Vec<&str> = abi::constants()
        .iter()
        .filter(|c| matches!(c.value, Value::Count(_) | Value::U32(_) | Value::Bit(_)))
        .map(|c| c.name)
        .collect();
    // The mirror as generated now (python_mirror_is_up_to_date holds the committed one to it).
    let dir = scratch_dir("py");
    let wire = dir.join("_wire.py");
    std::fs::write(&wire, abi::python_module()).unwrap();
    let out = Command::new("python3")
        .args(["-c", PY_LAYOUT])
        .arg(&wire)
        .arg(structs.join(","))
        .arg(consts.join(","))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python3 cannot load _wire.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        abi::layout_table(),
        "Python ctypes layout differs from Rust"
    );
}
