//! The import graph inside each folder of `src/`: for a folder module (a directory with a
//! `mod.rs`), its nodes are its files (`mod.rs` is `mod`) and child folders (one node each,
//! every file below counting as it); an edge `a → b` means code in `a` names `b` (a `use`
//! or a path through `crate::`, `super::`, `self::`, or in `mod.rs` a bare `child::`). A
//! name that `mod.rs` re-exports from a child (`pub use child::X`) counts as that child; a
//! `mod.rs`'s own declarations and re-exports are not edges. Comments and strings are
//! blanked first.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Blanks comments and string and char literals (newlines kept).
fn strip(text: &str) -> String {
    let b: Vec<char> = text.chars().collect();
    let n = b.len();
    let mut out: Vec<char> = Vec::with_capacity(n);
    let blank = |out: &mut Vec<char>, s: &[char]| {
        out.extend(s.iter().map(|&c| if c == '\n' { '\n' } else { ' ' }))
    };
    let mut i = 0;
    while i < n {
        let c = b[i];
        let prev_word = i > 0 && (b[i - 1].is_alphanumeric() || b[i - 1] == '_');
        if c == '/' && b.get(i + 1) == Some(&'/') {
            let j = (i..n).find(|&j| b[j] == '\n').unwrap_or(n);
            blank(&mut out, &b[i..j]);
            i = j;
        } else if c == '/' && b.get(i + 1) == Some(&'*') {
            let (mut depth, mut j) = (1, i + 2);
            while j < n && depth > 0 {
                if b[j] == '/' && b.get(j + 1) == Some(&'*') {
                    depth += 1;
                    j += 2;
                } else if b[j] == '*' && b.get(j + 1) == Some(&'/') {
                    depth -= 1;
                    j += 2;
                } else {
                    j += 1;
                }
            }
            blank(&mut out, &b[i..j]);
            i = j;
        } else if !prev_word && (c == 'r' || (c == 'b' && b.get(i + 1) == Some(&'r'))) && {
            let k = i + if c == 'b' { 2 } else { 1 };
            let h = (k..n).take_while(|&j| b[j] == '#').count();
            b.get(k + h) == Some(&'"')
        } {
            let k = i + if c == 'b' { 2 } else { 1 };
            let h = (k..n).take_while(|&j| b[j] == '#').count();
            let mut j = k + h + 1;
            while j < n && !(b[j] == '"' && (1..=h).all(|x| b.get(j + x) == Some(&'#'))) {
                j += 1;
            }
            let end = (j + 1 + h).min(n);
            blank(&mut out, &b[i..end]);
            i = end;
        } else if c == '"' || (c == 'b' && !prev_word && b.get(i + 1) == Some(&'"')) {
            let mut j = i + if c == 'b' { 2 } else { 1 };
            while j < n && b[j] != '"' {
                j += if b[j] == '\\' { 2 } else { 1 };
            }
            let end = (j + 1).min(n);
            blank(&mut out, &b[i..end]);
            i = end;
        } else if c == '\'' && b.get(i + 1) == Some(&'\\') {
            let j = (i + 2..n).find(|&j| b[j] == '\'').unwrap_or(n - 1);
            blank(&mut out, &b[i..=j]);
            i = j + 1;
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            blank(&mut out, &b[i..i + 3]);
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out.into_iter().collect()
}

#[derive(Clone, Debug)]
struct Tok {
    t: String,
    line: usize,
}

fn tokens(code: &str) -> Vec<Tok> {
    let b: Vec<char> = code.chars().collect();
    let (mut out, mut i, mut line) = (Vec::new(), 0, 1);
    while i < b.len() {
        let c = b[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_alphanumeric() || c == '_' {
            let j = (i..b.len())
                .find(|&j| !(b[j].is_alphanumeric() || b[j] == '_'))
                .unwrap_or(b.len());
            out.push(Tok {
                t: b[i..j].iter().collect(),
                line,
            });
            i = j;
        } else if c == ':' && b.get(i + 1) == Some(&':') {
            out.push(Tok {
                t: "::".into(),
                line,
            });
            i += 2;
        } else if !c.is_whitespace() {
            out.push(Tok {
                t: c.to_string(),
                line,
            });
            i += 1;
        } else {
            i += 1;
        }
    }
    out
}

fn is_ident(t: &str) -> bool {
    t.chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_')
}

/// One leaf of a `use` tree: its path, the name it binds, whether a glob.
struct Leaf {
    path: Vec<String>,
    name: Option<String>,
    glob: bool,
    line: usize,
}

/// A source file: its module path and what it names.
struct File {
    rel: String,
    module: Vec<String>,
    toks: Vec<Tok>,
    /// Token index ranges of inline `mod name { … }` blocks.
    inline: Vec<(usize, usize, String)>,
    /// (first token, one past the last, pub, depth 0, leaves).
    uses: Vec<(usize, usize, bool, bool, Vec<Leaf>)>,
}

fn close(toks: &[Tok], open: usize) -> usize {
    let mut d = 0;
    for (j, t) in toks.iter().enumerate().skip(open) {
        match t.t.as_str() {
            "{" => d += 1,
            "}" => {
                d -= 1;
                if d == 0 {
                    return j + 1;
                }
            }
            _ => {}
        }
    }
    toks.len()
}

fn use_tree(
    toks: &[Tok],
    mut i: usize,
    end: usize,
    prefix: &[String],
    leaves: &mut Vec<Leaf>,
) -> usize {
    let mut path = prefix.to_vec();
    if i < end && toks[i].t == "::" {
        i += 1;
    }
    while i < end {
        let t = toks[i].t.as_str();
        if t == "{" {
            i += 1;
            while i < end && toks[i].t != "}" {
                i = use_tree(toks, i, end, &path, leaves);
                if i < end && toks[i].t == "," {
                    i += 1;
                }
            }
            return i + 1;
        }
        if t == "*" {
            leaves.push(Leaf {
                path,
                name: None,
                glob: true,
                line: toks[i].line,
            });
            return i + 1;
        }
        if is_ident(t) {
            path.push(t.to_string());
            i += 1;
            if i < end && toks[i].t == "::" {
                i += 1;
                continue;
            }
            let mut name = path.last().cloned();
            if i + 1 < end && toks[i].t == "as" {
                name = Some(toks[i + 1].t.clone());
                i += 2;
            }
            if path.last().is_some_and(|s| s == "self") {
                path.pop();
                if name.as_deref() == Some("self") {
                    name = path.last().cloned();
                }
            }
            leaves.push(Leaf {
                path,
                name,
                glob: false,
                line: toks[i.min(end) - 1].line,
            });
            return i;
        }
        return i + 1;
    }
    i
}

impl File {
    fn read(src: &Path, path: &Path) -> File {
        let rel = path.strip_prefix(src).unwrap().with_extension("");
        let mut module: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().to_string())
            .collect();
        if module.last().is_some_and(|m| m == "mod") {
            module.pop();
        }
        let toks = tokens(&strip(&std::fs::read_to_string(path).unwrap()));
        let mut inline = Vec::new();
        let mut uses = Vec::new();
        let mut depth = 0;
        let mut i = 0;
        while i < toks.len() {
            let t = toks[i].t.as_str();
            match t {
                "{" => depth += 1,
                "}" => depth -= 1,
                "mod" if toks.get(i + 2).is_some_and(|x| x.t == "{") => {
                    inline.push((i + 2, close(&toks, i + 2), toks[i + 1].t.clone()));
                }
                "use" if i == 0 || toks[i - 1].t != "::" => {
                    let public = i > 0 && (toks[i - 1].t == "pub" || toks[i - 1].t == ")");
                    let end = (i..toks.len())
                        .find(|&j| toks[j].t == ";")
                        .unwrap_or(toks.len());
                    let mut leaves = Vec::new();
                    use_tree(&toks, i + 1, end, &[], &mut leaves);
                    uses.push((i, end + 1, public, depth == 0, leaves));
                    i = end;
                }
                _ => {}
            }
            i += 1;
        }
        File {
            rel: rel.display().to_string(),
            module,
            toks,
            inline,
            uses,
        }
    }

    /// The module a token is in (its inline `mod` blocks included).
    fn module_at(&self, i: usize) -> Vec<String> {
        let mut m = self.module.clone();
        for (a, b, name) in &self.inline {
            if *a < i && i < *b {
                m.push(name.clone());
            }
        }
        m
    }

    fn in_use(&self, i: usize) -> bool {
        self.uses.iter().any(|u| u.0 <= i && i < u.1)
    }

    /// Every path the file names: `(segments, line, token index, from a pub use, glob)`.
    fn paths(
        &self,
        children: &BTreeMap<Vec<String>, BTreeSet<String>>,
    ) -> Vec<(Vec<String>, usize, usize, bool, bool)> {
        let mut out = Vec::new();
        for u in &self.uses {
            for l in &u.4 {
                out.push((l.path.clone(), l.line, u.0, u.2, l.glob));
            }
        }
        let t = &self.toks;
        let mut i = 0;
        while i < t.len() {
            let start = is_ident(&t[i].t)
                && (i == 0 || t[i - 1].t != "::")
                && t.get(i + 1).is_some_and(|x| x.t == "::")
                && !self.in_use(i);
            let rooted = matches!(t[i].t.as_str(), "crate" | "super" | "self");
            if start
                && (rooted
                    || children
                        .get(&self.module_at(i))
                        .is_some_and(|c| c.contains(&t[i].t)))
            {
                let mut segs = vec![t[i].t.clone()];
                let mut j = i + 1;
                while j + 1 < t.len() && t[j].t == "::" && is_ident(&t[j + 1].t) {
                    segs.push(t[j + 1].t.clone());
                    j += 2;
                }
                out.push((segs, t[i].line, i, false, false));
                i = j;
                continue;
            }
            i += 1;
        }
        out
    }
}

/// `segs` as an absolute module path, written in `module`.
fn resolve(
    segs: &[String],
    module: &[String],
    children: &BTreeMap<Vec<String>, BTreeSet<String>>,
) -> Option<Vec<String>> {
    let first = segs.first()?;
    if first == "crate" {
        return Some(segs[1..].to_vec());
    }
    if first == "super" || first == "self" {
        let mut cur = module.to_vec();
        let mut k = 0;
        while k < segs.len() && (segs[k] == "super" || segs[k] == "self") {
            if segs[k] == "super" {
                cur.pop()?;
            }
            k += 1;
        }
        cur.extend_from_slice(&segs[k..]);
        return Some(cur);
    }
    if children.get(module).is_some_and(|c| c.contains(first)) {
        let mut cur = module.to_vec();
        cur.extend_from_slice(segs);
        return Some(cur);
    }
    None
}

/// Every `.rs` file below `dir`.
pub fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Per folder module (its path, e.g. `report/page`), its edges `a → b` with one place each.
pub fn folder_edges(src: &Path) -> BTreeMap<String, BTreeMap<(String, String), String>> {
    let mut paths = Vec::new();
    rs_files(src, &mut paths);
    paths.sort();
    let files: Vec<File> = paths.iter().map(|p| File::read(src, p)).collect();
    let mut children: BTreeMap<Vec<String>, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        if let Some((last, parent)) = f.module.split_last() {
            children
                .entry(parent.to_vec())
                .or_default()
                .insert(last.clone());
        }
        for (a, _, name) in &f.inline {
            children
                .entry(f.module_at(*a))
                .or_default()
                .insert(name.clone());
        }
    }
    let mut out = BTreeMap::new();
    for folder in files.iter().filter(|f| f.rel.ends_with("mod")) {
        let fp = &folder.module;
        let kids = children.get(fp).cloned().unwrap_or_default();
        // mod.rs's names: its own items ("mod") and what it takes from a child.
        let mut names: BTreeMap<String, String> = BTreeMap::new();
        let t = &folder.toks;
        let mut depth = 0;
        for i in 0..t.len() {
            match t[i].t.as_str() {
                "{" => depth += 1,
                "}" => depth -= 1,
                "fn" | "struct" | "enum" | "static" | "type" | "trait" | "union" | "const"
                | "mod"
                    if depth == 0 && t.get(i + 1).is_some_and(|x| is_ident(&x.t)) =>
                {
                    let n = &t[i + 1].t;
                    if !(t[i].t == "mod" && kids.contains(n)) {
                        names.insert(n.clone(), "mod".into());
                    }
                }
                "macro_rules" if t.get(i + 2).is_some() => {
                    names.insert(t[i + 2].t.clone(), "mod".into());
                }
                _ => {}
            }
        }
        for u in folder.uses.iter().filter(|u| u.3) {
            for l in &u.4 {
                let Some(ab) = resolve(&l.path, fp, &children) else {
                    continue;
                };
                let origin = (ab.len() > fp.len()
                    && ab[..fp.len()] == fp[..]
                    && kids.contains(&ab[fp.len()]))
                .then(|| ab[fp.len()].clone());
                if let (Some(n), Some(o)) = (&l.name, origin) {
                    names.insert(n.clone(), o);
                } else if let Some(n) = &l.name {
                    names.remove(n);
                }
            }
        }
        let mut edges: BTreeMap<(String, String), String> = BTreeMap::new();
        for f in files
            .iter()
            .filter(|f| f.module.len() >= fp.len() && f.module[..fp.len()] == fp[..])
        {
            let from = if f.module.len() == fp.len() {
                "mod".to_string()
            } else {
                f.module[fp.len()].clone()
            };
            for (segs, line, at, public, glob) in f.paths(&children) {
                let Some(ab) = resolve(&segs, &f.module_at(at), &children) else {
                    continue;
                };
                if (ab.len() <= fp.len() || ab[..fp.len()] != fp[..]) && !(glob && ab == *fp) {
                    continue;
                }
                let to = match ab.get(fp.len()) {
                    None => "mod".to_string(),
                    Some(x) if kids.contains(x) => x.clone(),
                    Some(x) => match names.get(x) {
                        Some(o) => o.clone(),
                        None => continue, // brought into mod.rs from outside the folder
                    },
                };
                if from == to || (from == "mod" && public) {
                    continue;
                }
                edges.entry((from.clone(), to)).or_insert(format!(
                    "src/{}.rs:{line} ({})",
                    f.rel,
                    segs.join("::")
                ));
            }
        }
        out.insert(
            if fp.is_empty() {
                "crate".into()
            } else {
                fp.join("/")
            },
            edges,
        );
    }
    out
}

/// The circles (strongly connected components of more than one node) of one folder.
pub fn circles(edges: &BTreeMap<(String, String), String>) -> Vec<BTreeSet<String>> {
    let nodes: BTreeSet<&String> = edges.keys().flat_map(|(a, b)| [a, b]).collect();
    let reach = |from: &String| -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from.clone()];
        while let Some(v) = stack.pop() {
            for ((a, b), _) in edges.iter() {
                if *a == v && seen.insert(b.clone()) {
                    stack.push(b.clone());
                }
            }
        }
        seen
    };
    let r: BTreeMap<&String, BTreeSet<String>> = nodes.iter().map(|n| (*n, reach(n))).collect();
    let mut out: Vec<BTreeSet<String>> = Vec::new();
    for n in &nodes {
        let comp: BTreeSet<String> = nodes
            .iter()
            .filter(|m| r[*n].contains(**m) && r[**m].contains(*n))
            .map(|m| (*m).clone())
            .collect();
        if comp.len() > 1 && !out.contains(&comp) {
            out.push(comp);
        }
    }
    out
}
