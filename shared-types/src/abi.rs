//! The wire contract described for other languages.
//!
//! [`structs`] lists every `#[repr(C)]` type of this crate with the C type of each field; the
//! offsets, sizes and alignments come from the compiler (`offset_of!`, `size_of`), the iceoryx2
//! type names from the types' `ZeroCopySend` implementations and the constants from this crate.
//! From that one table come:
//!
//! - [`c_header`]: `shared-types/include/hatn_types.h`, for C and C++ (the C++ structs carry
//!   iceoryx2's `IOX2_TYPE_NAME`, so `iox2::ServiceBuilder::publish_subscribe<T>()` matches the
//!   Rust type name; every size and offset is a static assertion);
//! - [`python_module`]: `client/python/hatn_client/_wire.py`, a ctypes mirror for reading
//!   recorded messages (MCAP) in Python without the compiled client, as
//!   `tests/python/mcap_frames.py` does (the client itself, a binding of `hatn-client`, takes
//!   its numpy dtypes from [`structs`]);
//! - [`layout_table`]: one line per type, field and constant, the text that the C, C++ and
//!   Python sides print back in the tests to prove they see the same layout.
//!
//! `cargo test -p hatn-types --test abi` fails when a committed file is out of date
//! (`HATN_BLESS=1` rewrites them), compiles a C and a C++ program against the header, and runs
//! the Python mirror, comparing what each sees with [`layout_table`].
//!
//! Each table entry destructures its Rust type without `..`, so a field added to a wire type
//! and not to the table is a compile error here.

use core::mem::{align_of, offset_of, size_of};
use std::fmt::Write as _;

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    AgentPrediction, AgentState, DT_S, Heartbeat, LAYOUT_VERSION, MAX_AGENTS, MAX_DIA, MAX_MODES,
    Mode, NO_ROUTE, PerceptionSnapshot, PredictionFrame, T_F, T_H, frame_flags, projection_kind,
    service, status,
};

/// One field of a wire type.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: &'static str,
    /// C element type: `uint8_t`, `uint32_t`, `uint64_t`, `float`, or another table type's C name.
    pub c_type: &'static str,
    /// Array dimensions, outermost first: constant names of [`constants`] or decimal numbers.
    pub dims: &'static [&'static str],
    pub offset: usize,
    pub size: usize,
}

/// One `#[repr(C)]` wire type.
#[derive(Debug, Clone, PartialEq)]
pub struct Struct {
    /// The Rust name, also the Python class name.
    pub name: &'static str,
    /// The C name (`hatn_` + Rust name).
    pub c_name: &'static str,
    pub doc: &'static str,
    /// The iceoryx2 type name, for the types that are a service's payload.
    pub type_name: Option<&'static str>,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<Field>,
}

/// The value of one constant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A count or size (array dimensions).
    Count(usize),
    /// An unsigned 32-bit value.
    U32(u32),
    /// A bit of a flags field.
    Bit(u32),
    F32(f32),
    Str(&'static str),
}

/// One constant, named without the `HATN_` prefix the C header adds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constant {
    pub name: &'static str,
    pub value: Value,
    pub doc: &'static str,
}

fn size_of_field<T, U>(_: impl for<'a> Fn(&'a T) -> &'a U) -> usize {
    size_of::<U>()
}

macro_rules! wire_struct {
    ($ty:ident, $doc:literal, $type_name:expr, {
        $($field:ident : $ctype:literal $([$dim:literal])* ),* $(,)?
    }) => {{
        // Exhaustive on purpose (no `..`): a new field must be added to this table.
        #[allow(dead_code)]
        fn exhaustive(x: &$ty) {
            let $ty { $($field: _),* } = x;
        }
        Struct {
            name: stringify!($ty),
            c_name: concat!("hatn_", stringify!($ty)),
            doc: $doc,
            type_name: $type_name,
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$(Field {
                name: stringify!($field),
                c_type: $ctype,
                dims: &[$($dim),*],
                offset: offset_of!($ty, $field),
                size: size_of_field(|x: &$ty| &x.$field),
            }),*],
        }
    }};
}

/// The iceoryx2 type name of a service payload.
fn type_name<T: ZeroCopySend>() -> Option<&'static str> {
    // SAFETY: only reads the name; the layout guarantee it stands for is what this module and
    // its tests check for every other language.
    Some(unsafe { <T as ZeroCopySend>::type_name() })
}

/// Every wire type, each after the types it contains.
pub fn structs() -> Vec<Struct> {
    vec![
        wire_struct!(AgentState, "One perceived agent, map frame (metres, m/s, radians).", None, {
            track_id: "uint32_t",
            kind: "uint8_t",
            _reserved: "uint8_t"["3"],
            x: "float",
            y: "float",
            vx: "float",
            vy: "float",
            yaw: "float",
            length: "float",
            width: "float",
        }),
        wire_struct!(
            PerceptionSnapshot,
            "One perception cycle, written by the perception side (service PERCEPTION).",
            type_name::<PerceptionSnapshot>(),
            {
                layout_version: "uint32_t",
                len: "uint32_t",
                seq: "uint64_t",
                stamp_ns: "uint64_t",
                agents: "hatn_AgentState"["MAX_AGENTS"],
            }
        ),
        wire_struct!(Mode, "One predicted future of one agent, map frame.", None, {
            probability: "float",
            route_id: "uint32_t",
            points: "float"["T_F"]["2"],
            sigma: "float"["T_F"],
        }),
        wire_struct!(
            AgentPrediction,
            "The daemon's prediction for one agent.",
            type_name::<AgentPrediction>(),
            {
                track_id: "uint32_t",
                status: "uint32_t",
                num_modes: "uint32_t",
                num_insertion: "uint32_t",
                insertion: "float"["MAX_DIA"],
                goal_distance_m: "float",
                _reserved: "uint32_t",
                source_stamp_ns: "uint64_t",
                modes: "hatn_Mode"["MAX_MODES"],
            }
        ),
        wire_struct!(
            PredictionFrame,
            "All predictions made from one perception snapshot (service PREDICTIONS).",
            type_name::<PredictionFrame>(),
            {
                layout_version: "uint32_t",
                len: "uint32_t",
                seq: "uint64_t",
                source_seq: "uint64_t",
                stamp_ns: "uint64_t",
                compute_ns: "uint64_t",
                flags: "uint32_t",
                rejected_agents: "uint32_t",
                instance: "uint64_t",
                published_ns: "uint64_t",
                input_wait_ns: "uint64_t",
                map_id: "uint64_t",
                agents: "hatn_AgentPrediction"["MAX_AGENTS"],
            }
        ),
        wire_struct!(
            Heartbeat,
            "Daemon liveness and counters (service HEARTBEAT).",
            type_name::<Heartbeat>(),
            {
                layout_version: "uint32_t",
                pid: "uint32_t",
                instance: "uint64_t",
                seq: "uint64_t",
                stamp_ns: "uint64_t",
                ticks: "uint64_t",
                rejected_snapshots: "uint64_t",
                rejected_agents: "uint64_t",
                last_source_seq: "uint64_t",
                skipped_snapshots: "uint64_t",
                duplicate_snapshots: "uint64_t",
                tracked_agents: "uint32_t",
                projection: "uint32_t",
                map_id: "uint64_t",
            }
        ),
    ]
}

/// Every constant of the contract.
pub fn constants() -> Vec<Constant> {
    use crate::AgentKind as K;
    let kind = |name, k: K, doc| Constant {
        name,
        value: Value::U32(k as u32),
        doc,
    };
    let bit = |name, v, doc| Constant {
        name,
        value: Value::Bit(v),
        doc,
    };
    let count = |name, v, doc| Constant {
        name,
        value: Value::Count(v),
        doc,
    };
    let text = |name, v, doc| Constant {
        name,
        value: Value::Str(v),
        doc,
    };
    vec![
        Constant {
            name: "LAYOUT_VERSION",
            value: Value::U32(LAYOUT_VERSION),
            doc: "Bumped whenever any wire type changes size, order or meaning.",
        },
        count(
            "T_H",
            T_H,
            "History length the models consume, in steps of DT_S.",
        ),
        count("T_F", T_F, "Prediction horizon, in steps of DT_S."),
        Constant {
            name: "DT_S",
            value: Value::F32(DT_S),
            doc: "Sampling period of perception and of predicted points, seconds.",
        },
        count(
            "MAX_AGENTS",
            MAX_AGENTS,
            "Most agents one snapshot or one frame carries.",
        ),
        count("MAX_MODES", MAX_MODES, "Most predicted modes per agent."),
        count(
            "MAX_DIA",
            MAX_DIA,
            "Most insertion probabilities per agent.",
        ),
        Constant {
            name: "NO_ROUTE",
            value: Value::U32(NO_ROUTE),
            doc: "Mode.route_id of a map-free (kinematic) mode.",
        },
        kind("KIND_UNKNOWN", K::Unknown, "AgentState.kind values."),
        kind("KIND_CAR", K::Car, ""),
        kind("KIND_TRUCK", K::Truck, ""),
        kind("KIND_BUS", K::Bus, ""),
        kind("KIND_MOTORCYCLE", K::Motorcycle, ""),
        kind("KIND_BICYCLE", K::Bicycle, ""),
        kind("KIND_PEDESTRIAN", K::Pedestrian, ""),
        bit(
            "STATUS_MODEL",
            status::MODEL,
            "AgentPrediction.status bits.",
        ),
        bit("STATUS_KINEMATIC_FALLBACK", status::KINEMATIC_FALLBACK, ""),
        bit("STATUS_OFF_MAP", status::OFF_MAP, ""),
        bit("STATUS_NOT_VEHICLE", status::NOT_VEHICLE, ""),
        bit("STATUS_SHORT_HISTORY", status::SHORT_HISTORY, ""),
        bit("STATUS_ADAPTED", status::ADAPTED, ""),
        bit("STATUS_REJECTED_INVALID", status::REJECTED_INVALID, ""),
        bit("STATUS_REJECTED_DUPLICATE", status::REJECTED_DUPLICATE, ""),
        bit("STATUS_ROUTE_INFERRED", status::ROUTE_INFERRED, ""),
        bit("STATUS_TRACK_RESTARTED", status::TRACK_RESTARTED, ""),
        bit(
            "STATUS_REJECTED_ANY",
            status::REJECTED_ANY,
            "Any rejection bit: the entry carries no usable prediction.",
        ),
        Constant {
            name: "PROJECTION_NONE",
            value: Value::U32(projection_kind::NONE),
            doc: "Heartbeat.projection values: how the daemon's map turns lat/lon into the \
                  wire's metres (NONE: no map).",
        },
        Constant {
            name: "PROJECTION_UTM",
            value: Value::U32(projection_kind::UTM),
            doc: "",
        },
        Constant {
            name: "PROJECTION_TMERC",
            value: Value::U32(projection_kind::TMERC),
            doc: "",
        },
        Constant {
            name: "PROJECTION_MGRS",
            value: Value::U32(projection_kind::MGRS),
            doc: "",
        },
        Constant {
            name: "PROJECTION_LOCAL",
            value: Value::U32(projection_kind::LOCAL),
            doc: "",
        },
        bit(
            "FRAME_TRUNCATED",
            frame_flags::TRUNCATED,
            "PredictionFrame.flags: more agents arrived than fit.",
        ),
        text(
            "SERVICE_PERCEPTION",
            service::PERCEPTION,
            "Service names, after \"<prefix>/\". Perception: publish-subscribe of \
             PerceptionSnapshot plus an event service of the same name; notify it after \
             every publish.",
        ),
        text(
            "SERVICE_PREDICTIONS",
            service::PREDICTIONS,
            "Publish-subscribe of PredictionFrame (history 1: a late subscriber gets the \
             newest frame), plus an event service of the same name notified after every frame \
             and shortly before it (event ids FRAME_EVENT_*).",
        ),
        count(
            "FRAME_EVENT_PUBLISHED",
            service::frame_event::PUBLISHED,
            "Event id on SERVICE_PREDICTIONS: a frame was published.",
        ),
        count(
            "FRAME_EVENT_SOON",
            service::frame_event::SOON,
            "Event id on SERVICE_PREDICTIONS: a frame is about to be published (the daemon is \
             predicting the tick's last vehicles); stay awake for it to take it at once.",
        ),
        text(
            "SERVICE_HEARTBEAT",
            service::HEARTBEAT,
            "Publish-subscribe of Heartbeat, about every 100 ms and after every frame.",
        ),
        text(
            "DEFAULT_PREFIX",
            service::DEFAULT_PREFIX,
            "Default deployment prefix (hatnd --prefix).",
        ),
    ]
}

/// Size in bytes of one element of C type `c_type`, looking struct types up in `structs`.
pub fn c_type_size(c_type: &str, structs: &[Struct]) -> Option<usize> {
    match c_type {
        "uint8_t" => Some(1),
        "uint32_t" | "float" => Some(4),
        "uint64_t" => Some(8),
        other => structs.iter().find(|s| s.c_name == other).map(|s| s.size),
    }
}

/// The value of an array dimension: a decimal number or a [`Value::Count`] constant's name.
pub fn dim_value(dim: &str) -> Option<usize> {
    if let Ok(n) = dim.parse() {
        return Some(n);
    }
    constants().iter().find_map(|c| match c.value {
        Value::Count(n) if c.name == dim => Some(n),
        _ => None,
    })
}

fn c_dim(dim: &str) -> String {
    if dim.parse::<usize>().is_ok() {
        dim.to_owned()
    } else {
        format!("HATN_{dim}")
    }
}

fn macro_case(name: &str) -> String {
    let mut out = String::new();
    for (i, ch) in name.chars().enumerate() {
        if ch.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(ch.to_ascii_uppercase());
    }
    out
}

fn c_value(v: Value) -> String {
    match v {
        Value::Count(n) => n.to_string(),
        Value::U32(n) if n == u32::MAX => "0xFFFFFFFFu".to_owned(),
        Value::U32(n) => format!("{n}u"),
        Value::Bit(n) => format!("0x{n:08X}u"),
        Value::F32(x) => format!("{x:?}f"),
        Value::Str(s) => format!("{s:?}"),
    }
}

fn py_value(v: Value) -> String {
    match v {
        Value::Count(n) => n.to_string(),
        Value::U32(n) if n == u32::MAX => "0xFFFFFFFF".to_owned(),
        Value::U32(n) => n.to_string(),
        Value::Bit(n) => format!("0x{n:08X}"),
        Value::F32(x) => format!("{x:?}"),
        Value::Str(s) => format!("{s:?}"),
    }
}

/// The canonical description the other languages print back: one line per struct
/// (`struct NAME size S align A`), per field (`field NAME.FIELD offset O size S`), per
/// payload type name (`type_name NAME TEXT`) and per numeric constant (`const NAME VALUE`).
pub fn layout_table() -> String {
    let mut out = String::new();
    for s in structs() {
        let _ = writeln!(out, "struct {} size {} align {}", s.name, s.size, s.align);
        for f in &s.fields {
            let _ = writeln!(
                out,
                "field {}.{} offset {} size {}",
                s.name, f.name, f.offset, f.size
            );
        }
        if let Some(t) = s.type_name {
            let _ = writeln!(out, "type_name {} {t}", s.name);
        }
    }
    for c in constants() {
        match c.value {
            Value::Count(n) => {
                let _ = writeln!(out, "const {} {n}", c.name);
            }
            Value::U32(n) | Value::Bit(n) => {
                let _ = writeln!(out, "const {} {n}", c.name);
            }
            Value::F32(_) | Value::Str(_) => {}
        }
    }
    out
}

fn wrap_comment(out: &mut String, indent: &str, text: &str) {
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && indent.len() + 3 + line.len() + 1 + word.len() > 96 {
            let _ = writeln!(out, "{indent}/* {line} */");
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        let _ = writeln!(out, "{indent}/* {line} */");
    }
}

/// `shared-types/include/hatn_types.h`.
pub fn c_header() -> String {
    let structs = structs();
    let mut o = String::new();
    let preamble = [
        format!(
            "/* hatn_types.h: the hatn wire contract (hatn-types, layout v{LAYOUT_VERSION}) for C and C++."
        ),
        " *".into(),
        " * GENERATED from shared-types/src/abi.rs; do not edit. Regenerate with".into(),
        " *   HATN_BLESS=1 cargo test -p hatn-types --test abi".into(),
        " * (the test fails while this file is out of date).".into(),
        " *".into(),
        " * hatnd publishes these types over iceoryx2 shared memory; read them in place from the"
            .into(),
        " * sample, never copy a frame. Service names are \"<prefix>/<leaf>\" (e.g.".into(),
        " * \"hatn/predictions\"). hatnd creates every service: open them, never create them, and"
            .into(),
        " * leave the QoS settings at their defaults so they match the daemon's. The payload type"
            .into(),
        " * names below carry the layout version, so iceoryx2 refuses (IncompatibleTypes) a".into(),
        " * program built against another layout instead of letting it misread memory. In C++ each"
            .into(),
        " * payload struct has the IOX2_TYPE_NAME iceoryx2 looks for; in C pass the".into(),
        " * HATN_*_TYPE_NAME string, sizeof and alignof to the payload type details.".into(),
        " * Counts (len, num_modes, num_insertion) must be clamped to the array sizes on read."
            .into(),
        " */".into(),
        "#ifndef HATN_TYPES_H".into(),
        "#define HATN_TYPES_H".into(),
        String::new(),
        "#include <stddef.h>".into(),
        "#include <stdint.h>".into(),
        String::new(),
        "#ifdef __cplusplus".into(),
        "#define HATN_STATIC_ASSERT(cond, msg) static_assert(cond, msg)".into(),
        "#define HATN_ALIGNOF(type) alignof(type)".into(),
        "#else".into(),
        "#define HATN_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)".into(),
        "#define HATN_ALIGNOF(type) _Alignof(type)".into(),
        "#endif".into(),
    ];
    for line in preamble {
        let _ = writeln!(o, "{line}");
    }
    for c in constants() {
        if !c.doc.is_empty() {
            o.push('\n');
            wrap_comment(&mut o, "", c.doc);
        }
        let _ = writeln!(o, "#define HATN_{} {}", c.name, c_value(c.value));
    }
    for s in &structs {
        o.push('\n');
        wrap_comment(&mut o, "", s.doc);
        let _ = writeln!(o, "typedef struct {} {{", s.c_name);
        if let Some(t) = s.type_name {
            let _ = writeln!(
                o,
                "#ifdef __cplusplus\n    static constexpr const char* IOX2_TYPE_NAME = {t:?};\n#endif"
            );
        }
        for f in &s.fields {
            let dims: String = f.dims.iter().map(|d| format!("[{}]", c_dim(d))).collect();
            let _ = writeln!(o, "    {} {}{};", f.c_type, f.name, dims);
        }
        let _ = writeln!(o, "}} {};", s.c_name);
        if let Some(t) = s.type_name {
            let _ = writeln!(o, "#define HATN_{}_TYPE_NAME {t:?}", macro_case(s.name));
        }
        let _ = writeln!(
            o,
            "HATN_STATIC_ASSERT(sizeof({n}) == {}, \"{n}: size differs from hatn-types\");",
            s.size,
            n = s.c_name
        );
        let _ = writeln!(
            o,
            "HATN_STATIC_ASSERT(HATN_ALIGNOF({n}) == {}, \"{n}: alignment differs from hatn-types\");",
            s.align,
            n = s.c_name
        );
        for f in &s.fields {
            let _ = writeln!(
                o,
                "HATN_STATIC_ASSERT(offsetof({n}, {f}) == {}, \"{n}.{f}: offset differs from hatn-types\");",
                f.offset,
                n = s.c_name,
                f = f.name
            );
        }
    }
    o.push_str("\n#endif /* HATN_TYPES_H */\n");
    o
}

fn py_type(c_type: &str) -> String {
    match c_type {
        "uint8_t" => "ctypes.c_uint8".to_owned(),
        "uint32_t" => "ctypes.c_uint32".to_owned(),
        "uint64_t" => "ctypes.c_uint64".to_owned(),
        "float" => "ctypes.c_float".to_owned(),
        other => other.trim_start_matches("hatn_").to_owned(),
    }
}

/// `client/python/hatn_client/_wire.py`: the ctypes mirror, its constants, and the Rust layout
/// it is checked against when imported.
pub fn python_module() -> String {
    let structs = structs();
    let mut o = String::new();
    let _ = writeln!(
        o,
        "# The hatn wire contract (hatn-types, layout v{LAYOUT_VERSION}) as ctypes structures.\n\
         #\n\
         # GENERATED from shared-types/src/abi.rs; do not edit. Regenerate with\n\
         #   HATN_BLESS=1 cargo test -p hatn-types --test abi\n\
         # (the test fails while this file is out of date).\n\
         #\n\
         # Payload classes carry type_name(), the iceoryx2 type name the Rust side declares; the\n\
         # iceoryx2 Python binding uses it with ctypes.sizeof and ctypes.alignment, so a mirror of\n\
         # another layout is refused with IncompatibleTypes. RUST_LAYOUT holds the sizes and\n\
         # offsets rustc computed; check_layout() (run on import) compares ctypes with it.\n\
         # ruff: noqa\n\
         \n\
         import ctypes\n"
    );
    for c in constants() {
        if !c.doc.is_empty() {
            o.push('\n');
            let _ = writeln!(o, "# {}", c.doc);
        }
        let _ = writeln!(o, "{} = {}", c.name, py_value(c.value));
    }
    for s in &structs {
        let _ = writeln!(o, "\n\nclass {}(ctypes.Structure):", s.name);
        let _ = writeln!(o, "    {:?}", s.doc);
        o.push_str("    _fields_ = [\n");
        for f in &s.fields {
            let mut t = py_type(f.c_type);
            for d in f.dims.iter().rev() {
                t = if t.contains(' ') {
                    format!("({t}) * {d}")
                } else {
                    format!("{t} * {d}")
                };
            }
            let _ = writeln!(o, "        ({:?}, {t}),", f.name);
        }
        o.push_str("    ]\n");
        if let Some(t) = s.type_name {
            let _ = writeln!(
                o,
                "\n    @staticmethod\n    def type_name() -> str:\n        return {t:?}"
            );
        }
    }
    o.push_str(
        "\n\n# name -> (size, alignment, {field: (offset, size)}), as rustc laid them out.\n",
    );
    o.push_str("RUST_LAYOUT = {\n");
    for s in &structs {
        let _ = writeln!(o, "    {:?}: ({}, {}, {{", s.name, s.size, s.align);
        for f in &s.fields {
            let _ = writeln!(o, "        {:?}: ({}, {}),", f.name, f.offset, f.size);
        }
        o.push_str("    }),\n");
    }
    o.push_str("}\n");
    o.push_str(
        "\n\ndef check_layout():\n    \
         \"\"\"Raises ImportError when ctypes lays a structure out differently from rustc.\"\"\"\n    \
         for name, (size, align, fields) in RUST_LAYOUT.items():\n        \
         cls = globals()[name]\n        \
         got = (ctypes.sizeof(cls), ctypes.alignment(cls))\n        \
         if got != (size, align):\n            \
         raise ImportError(f\"hatn_client: ctypes {name} has size/alignment {got}, hatn-types {(size, align)}\")\n        \
         for field, (offset, fsize) in fields.items():\n            \
         d = getattr(cls, field)\n            \
         if (d.offset, d.size) != (offset, fsize):\n                \
         raise ImportError(\n                    \
         f\"hatn_client: ctypes {name}.{field} at {(d.offset, d.size)}, hatn-types {(offset, fsize)}\"\n                \
         )\n\n\n\
         check_layout()\n",
    );
    o
}

#[cfg(test)]
mod tests;
