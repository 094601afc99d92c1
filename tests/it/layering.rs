//! The import graph of `src/`: every top-level module imports only modules before it in
//! the data flow (so no two import each other), as `src/lib.rs` documents; inside each
//! folder no two files import each other, even through others (`import_graph`).

use std::collections::BTreeSet;
use std::path::Path;

/// The data flow, first to last; `rng` is shared by the model and the study.
const ORDER: [&str; 8] = [
    "rng", "model", "study", "engine", "analysis", "results", "report", "run",
];

/// Edges `(from, to, file)` between top-level modules, from every `crate::to` path.
fn edges(src: &Path) -> BTreeSet<(String, String, String)> {
    let mut files = Vec::new();
    crate::import_graph::rs_files(src, &mut files);
    let mut out = BTreeSet::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let from = first.trim_end_matches(".rs").to_string();
        if from == "main" || from == "lib" {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        for (i, _) in text.match_indices("crate::") {
            let to: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if ORDER.contains(&to.as_str()) && to != from {
                out.insert((from.clone(), to, rel.display().to_string()));
            }
        }
    }
    out
}

fn rank(m: &str) -> usize {
    ORDER
        .iter()
        .position(|x| *x == m)
        .unwrap_or_else(|| panic!("top-level module `{m}` is not in the layering order"))
}

#[test]
fn top_level_modules_import_only_earlier_ones() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let e = edges(&src);
    assert!(e.len() > 10, "the scan found too few imports: {e:?}");
    let back: Vec<_> = e
        .iter()
        .filter(|(from, to, _)| rank(to) > rank(from))
        .map(|(from, to, file)| format!("{from} imports {to} (src/{file})"))
        .collect();
    assert!(
        back.is_empty(),
        "imports against the data flow:\n{}",
        back.join("\n")
    );
    // Every top-level module directory or file is in the order.
    for e in std::fs::read_dir(&src).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        let m = name.trim_end_matches(".rs");
        if m != "main" && m != "lib" {
            rank(m);
        }
    }
}

#[test]
fn the_layering_check_detects_a_backward_import() {
    // The same scan on a tree with `model` reaching up into `report` must object.
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::create_dir_all(src.join("model")).unwrap();
    std::fs::write(src.join("model/mod.rs"), "use crate::report::page;\n").unwrap();
    std::fs::write(src.join("report.rs"), "use crate::model::Metrics;\n").unwrap();
    let e = edges(src);
    assert!(
        e.iter()
            .any(|(f, t, _)| f == "model" && t == "report" && rank(t) > rank(f))
    );
    assert!(
        e.iter()
            .any(|(f, t, _)| f == "report" && t == "model" && rank(t) < rank(f))
    );
}

/// The float32 twin (`src/engine/step.rs`) keeps the shader's (`shaders/step.wgsl`) function
/// names in the shader's order, so the two can be read side by side; the differences are
/// named here: the twin's stand-ins for WGSL built-ins and buffer reads, its entry point,
/// and the shader's trace writer (the twin keeps no trace).
#[test]
fn the_float32_twin_keeps_the_shaders_functions_in_order() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let names = |path: &str, indented: bool| -> Vec<String> {
        std::fs::read_to_string(root.join(path))
            .unwrap()
            .lines()
            .filter_map(|l| {
                let l = if indented { l.trim_start() } else { l };
                let l = l.strip_prefix("pub ").unwrap_or(l);
                let rest = l.strip_prefix("fn ")?;
                Some(rest.split(['(', '<']).next()?.trim().to_string())
            })
            .collect()
    };
    // Rust for WGSL's round, clamp and vec2 constructor; the reference tables' reads; the
    // batch entry point.
    let twin_only = ["round", "clamp", "v2", "ref_s", "ref_q", "ref_dq", "run"];
    let shader_only = ["write_trace"];
    let twin: Vec<String> = names("src/engine/step.rs", true)
        .into_iter()
        .filter(|n| !twin_only.contains(&n.as_str()))
        .collect();
    let shader: Vec<String> = names("shaders/step.wgsl", false)
        .into_iter()
        .filter(|n| !shader_only.contains(&n.as_str()))
        .collect();
    assert!(shader.len() >= 20, "the shader's functions: {shader:?}");
    assert_eq!(
        twin, shader,
        "src/engine/step.rs and shaders/step.wgsl no longer name and order their functions alike"
    );
}

/// No folder of `src/` has an import circle among its files ([`crate::import_graph`]): each
/// folder's files can be read in an order where each names only those before it.
#[test]
fn no_folder_has_an_import_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let all = crate::import_graph::folder_edges(&src);
    // The scan sees the folders and the edges it should.
    for (folder, edge) in [
        ("report/page", ("mod", "charts")),
        ("report/page", ("charts", "context")),
        ("engine/gpu", ("run", "mod")),
        ("study/validate", ("keys", "value")),
        ("results", ("write", "rows")),
    ] {
        let e = all
            .get(folder)
            .unwrap_or_else(|| panic!("no folder {folder}: {:?}", all.keys()));
        assert!(
            e.contains_key(&(edge.0.to_string(), edge.1.to_string())),
            "{folder}: no edge {edge:?} in {e:?}"
        );
    }
    let mut bad = Vec::new();
    for (folder, edges) in &all {
        for c in crate::import_graph::circles(edges) {
            let inside: Vec<String> = edges
                .iter()
                .filter(|((a, b), _)| c.contains(a) && c.contains(b))
                .map(|((a, b), at)| format!("  {a} → {b}: {at}"))
                .collect();
            bad.push(format!("src/{folder}/: {c:?}\n{}", inside.join("\n")));
        }
    }
    assert!(
        bad.is_empty(),
        "import circles inside folders:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_circle_check_detects_circles_between_siblings_and_through_mod_rs() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let put = |p: &str, text: &str| {
        let p = src.join(p);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    };
    put("lib.rs", "pub mod a;\npub mod b;\npub mod c;\n");
    // Siblings naming each other (one through a grouped use, one through a path).
    put("a/mod.rs", "mod x;\nmod y;\n");
    put(
        "a/x.rs",
        "use super::{y::{f, g}};\n// use super::nothing;\n",
    );
    put(
        "a/y.rs",
        "fn h() { crate::a::x::k(); let s = \"super::x\"; }\n",
    );
    // A child using mod.rs's own item while mod.rs's code uses the child.
    put("b/mod.rs", "mod z;\npub struct S;\nfn k() { z::f() }\n");
    put("b/z.rs", "use super::S;\n");
    // A re-export resolved to its child: p → q directly, q → p through `pub use p::T`.
    put(
        "c/mod.rs",
        "mod p;\nmod q;\npub use p::T;\npub use self::q::U;\n",
    );
    put("c/p.rs", "use super::q::U;\n");
    put("c/q.rs", "use super::T;\n");
    let all = crate::import_graph::folder_edges(src);
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<_>>();
    assert_eq!(
        crate::import_graph::circles(&all["a"]),
        vec![set(&["x", "y"])]
    );
    assert_eq!(
        crate::import_graph::circles(&all["b"]),
        vec![set(&["mod", "z"])]
    );
    assert_eq!(
        crate::import_graph::circles(&all["c"]),
        vec![set(&["p", "q"])]
    );
    // Re-exports alone are not edges of mod.rs, and comments and strings are not read.
    assert!(!all["c"].keys().any(|(a, _)| a == "mod"), "{:?}", all["c"]);
    assert!(
        !all["a"].keys().any(|(_, b)| b == "nothing" || b == "mod"),
        "{:?}",
        all["a"]
    );
}
