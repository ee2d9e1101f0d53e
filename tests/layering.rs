//! The layering rule of ARCHITECTURE.md ("Layers"), checked on the source text: every
//! `crate::`, `super::`, `self::` and `mlc::` path in `src/` (unit tests included) is resolved to
//! the file that defines it, and the test fails, naming file, line and rule, on
//! - an import of a top-level module that the importing module's row of [`RULE`] does not allow;
//! - a circle of imports between files of one module that are not each other's ancestors (a file
//!   may use its parent's items and its children's; items a parent re-exports count as the file
//!   that defines them);
//! - a path that climbs with `super::super::` (write it from `crate::`).
//!
//! Known violations in files that other work is changing are in [`ALLOWED`] (none today), each
//! with why; a stale entry fails too, so an entry is removed with the fix. The checker itself is
//! tested on small made-up trees, so it cannot pass by finding nothing.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Which top-level modules of the library each module may import (ARCHITECTURE.md, "Layers").
/// The binary (`main.rs`, `cmd/`) may import anything in the library.
const RULE: &[(&str, &[&str])] = &[
    ("law", &[]),
    ("plant", &[]),
    ("cost", &[]),
    ("validate", &[]),
    ("store", &[]),
    ("analysis", &["cost"]),
    ("gp", &["law", "cost", "validate"]),
    ("jit", &["gp", "law"]),
    ("sim", &["plant", "analysis", "cost"]),
    ("rt", &["law", "plant", "analysis"]),
    (
        "campaign",
        &[
            "law", "plant", "cost", "validate", "analysis", "gp", "jit", "sim", "rt", "store",
        ],
    ),
    (
        "web",
        &["campaign", "store", "analysis", "gp", "jit", "law"],
    ),
];

/// A known violation the owner of the file removes with the fix.
struct Allowed {
    /// The importing file.
    file: &'static str,
    /// For a circle: the imported file whose edge is ignored; for `super::super`: "super::super".
    what: &'static str,
    why: &'static str,
}

const ALLOWED: &[Allowed] = &[];

#[test]
fn src_follows_the_layering_rule() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    collect(&root.join("src"), root, &mut files);
    files.sort();
    assert!(
        files.len() > 50,
        "found only {} files under src/",
        files.len()
    );
    let report = check(&files);
    // The scan must have seen the tree's real arrows, or it checks nothing.
    for arrow in [
        ("campaign", "gp"),
        ("jit", "gp"),
        ("rt", "plant"),
        ("web", "store"),
    ] {
        assert!(
            report
                .arrows
                .contains(&(arrow.0.to_string(), arrow.1.to_string())),
            "the scan did not see {} -> {}",
            arrow.0,
            arrow.1
        );
    }
    let mut failures = report.violations.clone();
    for a in ALLOWED {
        if !report.allowed_used.contains(&(a.file, a.what)) {
            failures.push(format!(
                "{}: the allow-list entry for `{}` ({}) matches nothing any more: remove it",
                a.file, a.what, a.why
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} layering violation(s) (see ARCHITECTURE.md, \"Layers\"):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

fn collect(dir: &Path, root: &Path, out: &mut Vec<(String, String)>) {
    for e in std::fs::read_dir(dir).expect("read src/") {
        let p = e.expect("dir entry").path();
        if p.is_dir() {
            collect(&p, root, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let rel = p.strip_prefix(root).expect("under the root");
            let text = std::fs::read_to_string(&p).expect("read a source file");
            out.push((rel.to_string_lossy().replace('\\', "/"), text));
        }
    }
}

/// A module path: which crate (`false` the library, `true` the binary) and the segments.
type ModPath = (bool, Vec<String>);

/// One path found in a file.
struct Use {
    file: usize,
    line: usize,
    text: String,
    target: ModPath,
    climbs: usize,
}

#[derive(Default)]
struct Report {
    violations: Vec<String>,
    /// Top-level arrows seen (library modules only).
    arrows: BTreeSet<(String, String)>,
    allowed_used: BTreeSet<(&'static str, &'static str)>,
}

/// The module path a file defines (`src/campaign/run/rig.rs` -> campaign::run::rig).
fn module_of(path: &str) -> ModPath {
    let rel = path.trim_start_matches("src/").trim_end_matches(".rs");
    let mut segs: Vec<String> = rel.split('/').map(str::to_string).collect();
    if segs.last().is_some_and(|s| s == "mod") {
        segs.pop();
    }
    match segs.first().map(String::as_str) {
        Some("lib") if segs.len() == 1 => (false, Vec::new()),
        Some("main") if segs.len() == 1 => (true, Vec::new()),
        Some("cmd") => (true, segs),
        _ => (false, segs),
    }
}

fn check(files: &[(String, String)]) -> Report {
    // Pass 1: every module (file or inline `mod x {`) and the file it lives in.
    let mut modules: BTreeMap<ModPath, usize> = BTreeMap::new();
    for (i, (path, text)) in files.iter().enumerate() {
        let base = module_of(path);
        modules.insert(base.clone(), i);
        for (_, stack) in lines_with_modules(text) {
            let mut m = base.clone();
            m.1.extend(stack);
            modules.entry(m).or_insert(i);
        }
    }
    // Pass 2: every path, resolved to an absolute module path.
    let mut uses = Vec::new();
    let mut reexports: BTreeMap<(ModPath, String), ModPath> = BTreeMap::new();
    for (i, (path, text)) in files.iter().enumerate() {
        let base = module_of(path);
        let mut pending: Option<(usize, bool, String)> = None;
        for (n, (line, stack)) in lines_with_modules(text).into_iter().enumerate() {
            let mut here = base.clone();
            here.1.extend(stack);
            let code = strip(line);
            let trimmed = code.trim();
            let (start, is_pub, stmt) = match pending.take() {
                Some((s, p, mut acc)) => {
                    acc.push(' ');
                    acc.push_str(trimmed);
                    (s, p, acc)
                }
                None => match use_statement(trimmed) {
                    Some((p, rest)) => (n, p, rest.to_string()),
                    None => {
                        for text in code_paths(&code) {
                            if let Some((target, climbs)) = absolute(&here, &text, &modules) {
                                uses.push(Use {
                                    file: i,
                                    line: n + 1,
                                    text,
                                    target,
                                    climbs,
                                });
                            }
                        }
                        continue;
                    }
                },
            };
            let Some(end) = stmt.find(';') else {
                pending = Some((start, is_pub, stmt));
                continue;
            };
            for text in expand(&stmt[..end]) {
                let (text, alias) = match text.split_once(" as ") {
                    Some((t, a)) => (t.trim().to_string(), Some(a.trim().to_string())),
                    None => (text, None),
                };
                let text = text.trim_end_matches("::self").to_string();
                if let Some((target, climbs)) = absolute(&here, &text, &modules) {
                    if is_pub {
                        let name = alias
                            .or_else(|| target.1.last().cloned())
                            .unwrap_or_default();
                        reexports.insert((here.clone(), name), target.clone());
                    }
                    uses.push(Use {
                        file: i,
                        line: start + 1,
                        text,
                        target,
                        climbs,
                    });
                }
            }
        }
    }

    let allowed = |file: &str, what: &str| {
        ALLOWED
            .iter()
            .find(|a| a.file == file && a.what == what)
            .map(|a| (a.file, a.what))
    };
    let mut report = Report::default();
    let mut edges: BTreeMap<usize, BTreeMap<usize, (usize, String)>> = BTreeMap::new();
    for u in &uses {
        let path = &files[u.file].0;
        let from = module_of(path);
        if u.climbs >= 2 {
            match allowed(path, "super::super") {
                Some(a) => {
                    report.allowed_used.insert(a);
                }
                None => report.violations.push(format!(
                    "{path}:{}: `{}` climbs with super::super: write the path from crate::",
                    u.line, u.text
                )),
            }
        }
        // The layer rule, between top-level modules of the library.
        if !from.0
            && !u.target.0
            && let (Some(a), Some(b)) = (from.1.first(), u.target.1.first())
            && a != b
            && modules.contains_key(&(false, vec![b.clone()]))
        {
            report.arrows.insert((a.clone(), b.clone()));
            let may = RULE.iter().find(|(m, _)| m == a).map(|(_, may)| *may);
            match may {
                Some(may) if may.contains(&b.as_str()) => {}
                Some(may) => report.violations.push(format!(
                    "{path}:{}: `{}`: {a} may import {}, not {b}",
                    u.line,
                    u.text,
                    if may.is_empty() {
                        "nothing of ours".to_string()
                    } else {
                        format!("only {}", may.join(", "))
                    }
                )),
                None => report.violations.push(format!(
                    "{path}:{}: module {a} has no row in the layering rule",
                    u.line
                )),
            }
        }
        // File-level arrows within one top-level module, for the circles.
        let Some(to) = defining_file(&u.target, &modules, &reexports) else {
            continue;
        };
        let to_mod = module_of(&files[to].0);
        let related = to_mod.1.starts_with(&from.1) || from.1.starts_with(&to_mod.1);
        if to == u.file || from.0 != to_mod.0 || related || from.1.first() != to_mod.1.first() {
            continue;
        }
        if let Some(a) = allowed(path, &files[to].0) {
            report.allowed_used.insert(a);
            continue;
        }
        edges
            .entry(u.file)
            .or_default()
            .entry(to)
            .or_insert((u.line, u.text.clone()));
    }
    for scc in circles(files.len(), &edges) {
        let names: Vec<&str> = scc.iter().map(|&f| files[f].0.as_str()).collect();
        let mut lines = Vec::new();
        for &a in &scc {
            for (b, (line, text)) in edges.get(&a).into_iter().flatten() {
                if scc.contains(b) {
                    lines.push(format!(
                        "    {}:{line}: `{text}` -> {}",
                        files[a].0, files[*b].0
                    ));
                }
            }
        }
        report.violations.push(format!(
            "import circle between sibling files {}:\n{}",
            names.join(", "),
            lines.join("\n")
        ));
    }
    report
}

/// Each line with the stack of inline modules (`mod tests {`) it is in. Relies on rustfmt's
/// layout: an inline module closes with a `}` at the indentation that opened it.
fn lines_with_modules(text: &str) -> Vec<(&str, Vec<String>)> {
    let mut stack: Vec<(usize, String)> = Vec::new();
    let mut out = Vec::new();
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        if line.trim() == "}" && stack.last().is_some_and(|(i, _)| *i == indent) {
            stack.pop();
        }
        out.push((line, stack.iter().map(|(_, m)| m.clone()).collect()));
        let t = line.trim();
        let t = t.strip_prefix("pub(crate) ").unwrap_or(t);
        let t = t.strip_prefix("pub ").unwrap_or(t);
        if let Some(name) = t.strip_prefix("mod ").and_then(|r| r.strip_suffix(" {"))
            && name.chars().all(|c| c.is_alphanumeric() || c == '_')
        {
            stack.push((indent, name.to_string()));
        }
    }
    out
}

/// The line without comments and with string and char literals emptied.
fn strip(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '/' if chars.peek() == Some(&'/') => break,
            '"' => {
                out.push_str("\"\"");
                while let Some(d) = chars.next() {
                    match d {
                        '\\' => {
                            chars.next();
                        }
                        '"' => break,
                        _ => {}
                    }
                }
            }
            '\'' => {
                // a char literal ('x', '\n', '"'), or a lifetime ('a) left as it is
                let rest: String = chars.clone().take(3).collect();
                let skip = if rest.starts_with('\\') {
                    rest.find('\'').map(|i| i + 1)
                } else if rest.chars().nth(1) == Some('\'') {
                    Some(2)
                } else {
                    None
                };
                match skip {
                    Some(k) => {
                        for _ in 0..k {
                            chars.next();
                        }
                        out.push_str("' '");
                    }
                    None => out.push(c),
                }
            }
            _ => out.push(c),
        }
    }
    out
}

/// `use ...` (or `pub use ...`) at the start of a line: whether it is public, and the rest.
fn use_statement(line: &str) -> Option<(bool, &str)> {
    if let Some(r) = line.strip_prefix("use ") {
        return Some((false, r));
    }
    let r = line.strip_prefix("pub")?;
    let r = match r.strip_prefix('(') {
        Some(inner) => inner.split_once(')')?.1,
        None => r,
    };
    r.strip_prefix(" use ").map(|r| (true, r))
}

/// Expand a use tree: `a::{b, c::{d, self}}` -> `a::b`, `a::c::d`, `a::c::self`.
fn expand(tree: &str) -> Vec<String> {
    let tree: String = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    let tree = tree.replace(":: ", "::").replace(" ::", "::");
    let Some(open) = tree.find('{') else {
        return vec![tree.trim().to_string()];
    };
    let prefix = &tree[..open];
    let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
    let (mut parts, mut depth, mut cur) = (Vec::new(), 0, String::new());
    for c in inner.chars() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            _ => {}
        }
        if c == ',' && depth == 0 {
            parts.push(std::mem::take(&mut cur));
        } else {
            cur.push(c);
        }
    }
    parts.push(cur);
    parts
        .iter()
        .map(|p| p.trim())
        .filter(|p| !p.is_empty())
        .flat_map(|p| expand(p).into_iter().map(|e| format!("{prefix}{e}")))
        .collect()
}

/// Paths starting with `crate`, `super`, `self` or `mlc` in a line of code.
fn code_paths(code: &str) -> Vec<String> {
    let bytes = code.as_bytes();
    let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let start_ok = i == 0 || !word(bytes[i - 1]);
        let head = ["crate::", "super::", "self::", "mlc::"]
            .into_iter()
            .find(|h| code[i..].starts_with(h));
        match head {
            Some(h) if start_ok => {
                let mut j = i + h.len();
                loop {
                    while j < bytes.len() && word(bytes[j]) {
                        j += 1;
                    }
                    if code[j..].starts_with("::") && bytes.get(j + 2).is_some_and(|&b| word(b)) {
                        j += 2;
                    } else {
                        break;
                    }
                }
                out.push(code[i..j].to_string());
                i = j;
            }
            _ => i += 1,
        }
    }
    out
}

/// The absolute module path of `text` seen from module `here`, and how many `super`s it climbs;
/// `None` for a path into another crate.
fn absolute(
    here: &ModPath,
    text: &str,
    modules: &BTreeMap<ModPath, usize>,
) -> Option<(ModPath, usize)> {
    let segs: Vec<&str> = text.split("::").map(str::trim).collect();
    let (mut target, rest, climbs) = match segs[0] {
        "crate" => ((here.0, Vec::new()), &segs[1..], 0),
        "mlc" if here.0 => ((false, Vec::new()), &segs[1..], 0),
        "super" | "self" => {
            let mut t = here.clone();
            let mut k = 0;
            let mut climbs = 0;
            while k < segs.len() && (segs[k] == "super" || segs[k] == "self") {
                if segs[k] == "super" {
                    t.1.pop();
                    climbs += 1;
                }
                k += 1;
            }
            (t, &segs[k..], climbs)
        }
        first => {
            // a relative path into a child module (`use config::X` in mod.rs), else extern
            let mut child = here.clone();
            child.1.push(first.to_string());
            if !modules.contains_key(&child) {
                return None;
            }
            (child, &segs[1..], 0)
        }
    };
    target.1.extend(rest.iter().map(|s| s.to_string()));
    Some((target, climbs))
}

/// The file that defines what `target` names: the deepest module on its path, or, for an item a
/// module re-exports, the file the re-export points to.
fn defining_file(
    target: &ModPath,
    modules: &BTreeMap<ModPath, usize>,
    reexports: &BTreeMap<(ModPath, String), ModPath>,
) -> Option<usize> {
    let mut t = target.clone();
    for _ in 0..8 {
        let n = (0..=t.1.len())
            .rev()
            .find(|&n| modules.contains_key(&(t.0, t.1[..n].to_vec())))?;
        let module = (t.0, t.1[..n].to_vec());
        match t
            .1
            .get(n)
            .and_then(|item| reexports.get(&(module.clone(), item.clone())))
        {
            Some(next) if *next != t => {
                let mut next = next.clone();
                next.1.extend(t.1[n + 1..].iter().cloned());
                t = next;
            }
            _ => return modules.get(&module).copied(),
        }
    }
    None
}

/// The strongly connected components of more than one file (Tarjan).
fn circles(n: usize, edges: &BTreeMap<usize, BTreeMap<usize, (usize, String)>>) -> Vec<Vec<usize>> {
    struct T<'a> {
        edges: &'a BTreeMap<usize, BTreeMap<usize, (usize, String)>>,
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(t: &mut T, v: usize) {
        t.index[v] = Some(t.next);
        t.low[v] = t.next;
        t.next += 1;
        t.stack.push(v);
        t.on[v] = true;
        let succ: Vec<usize> = t
            .edges
            .get(&v)
            .into_iter()
            .flat_map(|m| m.keys().copied())
            .collect();
        for w in succ {
            match t.index[w] {
                None => {
                    visit(t, w);
                    t.low[v] = t.low[v].min(t.low[w]);
                }
                Some(iw) if t.on[w] => t.low[v] = t.low[v].min(iw),
                Some(_) => {}
            }
        }
        if Some(t.low[v]) == t.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on[w] = false;
                comp.push(w);
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                t.out.push(comp);
            }
        }
    }
    let mut t = T {
        edges,
        index: vec![None; n],
        low: vec![0; n],
        on: vec![false; n],
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in 0..n {
        if t.index[v].is_none() {
            visit(&mut t, v);
        }
    }
    t.out
}

fn tree(files: &[(&str, &str)]) -> Vec<(String, String)> {
    files
        .iter()
        .map(|(p, t)| (p.to_string(), t.to_string()))
        .collect()
}

#[test]
fn the_checker_reports_a_forbidden_arrow_with_file_line_and_rule() {
    let files = tree(&[
        ("src/lib.rs", "pub mod gp;\npub mod sim;\n"),
        ("src/gp/mod.rs", "//! gp\n\nuse crate::sim::Plant;\n"),
        ("src/sim/mod.rs", "pub struct Plant;\n"),
    ]);
    let r = check(&files);
    assert_eq!(r.violations.len(), 1, "{:?}", r.violations);
    assert!(
        r.violations[0]
            .starts_with("src/gp/mod.rs:3: `crate::sim::Plant`: gp may import only law, cost"),
        "{}",
        r.violations[0]
    );
}

#[test]
fn the_checker_reads_use_trees_over_several_lines_and_ignores_strings_and_comments() {
    let files = tree(&[
        ("src/lib.rs", "pub mod rt;\npub mod sim;\npub mod law;\n"),
        (
            "src/rt/mod.rs",
            "use crate::{\n    law::Law,\n    sim::Gmfm,\n};\n// crate::sim::X in a comment\n\
             const S: &str = \"crate::sim::Y\";\n",
        ),
        ("src/sim/mod.rs", ""),
        ("src/law.rs", ""),
    ]);
    let r = check(&files);
    assert_eq!(r.violations.len(), 1, "{:?}", r.violations);
    assert!(r.violations[0].starts_with("src/rt/mod.rs:1: `crate::sim::Gmfm`"));
    assert!(r.arrows.contains(&("rt".into(), "law".into())));
}

#[test]
fn the_checker_sees_unit_tests_circles_through_reexports_and_climbing() {
    let files = tree(&[
        (
            "src/lib.rs",
            "pub mod campaign;\npub mod rt;\npub mod sim;\n",
        ),
        ("src/campaign/mod.rs", "mod a;\nmod b;\npub use b::thing;\n"),
        (
            "src/campaign/a.rs",
            "use super::thing;\npub fn other() {}\n",
        ),
        (
            "src/campaign/b.rs",
            "pub fn thing() {}\nmod c {\n    fn f() { super::super::a::other() }\n}\n",
        ),
        (
            "src/rt/mod.rs",
            "#[cfg(test)]\nmod tests {\n    use super::*;\n    use crate::sim::Gmfm;\n}\n",
        ),
        ("src/sim/mod.rs", ""),
    ]);
    let r = check(&files);
    let all = r.violations.join("\n");
    assert!(
        all.contains("src/rt/mod.rs:4: `crate::sim::Gmfm`: rt may import"),
        "{all}"
    );
    assert!(
        all.contains("src/campaign/b.rs:3: `super::super::a::other` climbs"),
        "{all}"
    );
    assert!(
        all.contains("import circle between sibling files src/campaign/a.rs, src/campaign/b.rs"),
        "{all}"
    );
    assert_eq!(r.violations.len(), 3, "{all}");
}
