//! `cargo xtask layers`: the layering rules of issue 21, checked. In every
//! crate a module imports only modules below it (no import cycle between
//! the modules of a crate), and no non-test source file is over 1,000
//! lines.
//!
//! The import graph is the one `tools/modgraph.py` builds, ported: file
//! modules as nodes, an edge for every `use crate::/super::/self::` path
//! and every such path in the code, resolved to the longest module prefix.
//! A module may use its ancestors and its own descendants; every other
//! edge counts between the two siblings under the modules' lowest common
//! ancestor, and a strongly connected set of siblings is a cycle. Text
//! only (no macro expansion, no `#[path]`), so it needs nothing but std.

use anyhow::{bail, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::sh::workspace_root;

const USAGE: &str = "\
usage: cargo xtask layers [--allow CRATE]... [-v] [CRATE]...

Checks the src/ of every workspace member and of firmware/mcu (or only the
CRATEs given, as paths from the workspace root, e.g. protocol host/plant):
  - import cycles between the modules of a crate: a module may use its
    parent (super::) and its own descendants; siblings must not use each
    other in a circle, directly or through others;
  - non-test .rs files over 1,000 lines, counted without their inline
    `#[cfg(test)] mod name { .. }` blocks (tests.rs files, files under a
    tests/ directory and `#[cfg(test)] mod name;` files are test code).
Fails if a crate not named by --allow has either.

options:
  --allow CRATE   report CRATE's findings without failing, e.g. while its
                  refactor is in flight: --allow host/bench
  -v              also print every module's imports of other modules
";

/// Longest non-test source file, lines.
pub const MAX_LINES: usize = 1_000;

/// Crates outside the workspace's members that are checked as well.
const EXTRA_CRATES: &[&str] = &["firmware/mcu"];

/// A module by its path from the crate root (`[]` is the root).
type ModPath = Vec<String>;

/// What `layers` found in one crate's `src`.
#[derive(Debug, Default)]
pub struct Analysis {
    /// Module -> the modules it imports (test code left out).
    pub edges: BTreeMap<ModPath, BTreeSet<ModPath>>,
    /// Each import cycle: its sibling modules and their edges within it.
    pub cycles: Vec<Vec<(ModPath, Vec<ModPath>)>>,
    /// Non-test files over [`MAX_LINES`], with their non-test line count.
    pub long_files: Vec<(PathBuf, usize)>,
    /// Modules found (file modules, test ones included).
    pub modules: usize,
}

pub fn run(args: &[String]) -> Result<()> {
    let mut allow: Vec<String> = Vec::new();
    let mut only: Vec<String> = Vec::new();
    let mut verbose = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--allow" => {
                let Some(c) = it.next() else {
                    bail!("--allow needs a crate path (e.g. host/bench)");
                };
                allow.push(normalise(c));
            }
            "-v" | "--verbose" => verbose = true,
            "help" | "-h" | "--help" => {
                print!("{USAGE}");
                return Ok(());
            }
            other if other.starts_with('-') => {
                eprint!("{USAGE}");
                bail!("layers: unknown option `{other}`");
            }
            krate => only.push(normalise(krate)),
        }
    }
    let root = workspace_root();
    let mut crates = workspace_members(&root)?;
    crates.extend(EXTRA_CRATES.iter().map(|c| c.to_string()));
    for c in allow.iter().chain(&only) {
        if !crates.contains(c) {
            bail!(
                "layers: `{c}` is not a crate here; crates: {}",
                crates.join(" ")
            );
        }
    }
    if !only.is_empty() {
        crates.retain(|c| only.contains(c));
    }

    let mut failed = Vec::new();
    for krate in &crates {
        let src = root.join(krate).join("src");
        if !src.is_dir() {
            continue;
        }
        let a = analyse(&src).with_context(|| format!("layers: reading {}", src.display()))?;
        if verbose {
            for (m, targets) in &a.edges {
                println!("layers: {krate}: {} -> {}", name(m), names(targets));
            }
        }
        for cycle in &a.cycles {
            let members: Vec<String> = cycle.iter().map(|(m, _)| name(m)).collect();
            println!("layers: {krate}: CYCLE {}", members.join(" "));
            for (m, targets) in cycle {
                println!("    {} -> {}", name(m), names(targets));
            }
        }
        for (file, lines) in &a.long_files {
            let shown = file.strip_prefix(&root).unwrap_or(file);
            println!(
                "layers: {krate}: {} has {lines} non-test lines (more than {MAX_LINES})",
                shown.display()
            );
        }
        let bad = !a.cycles.is_empty() || !a.long_files.is_empty();
        match (bad, allow.contains(krate)) {
            (false, _) => println!("layers: {krate}: ok ({} modules)", a.modules),
            (true, true) => println!("layers: {krate}: allowed (--allow)"),
            (true, false) => failed.push(krate.clone()),
        }
    }
    if !failed.is_empty() {
        bail!(
            "layers: import cycles or files over {MAX_LINES} lines in {}",
            failed.join(", ")
        );
    }
    Ok(())
}

/// `host/bench/` and `./host/bench` name the crate `host/bench`.
fn normalise(krate: &str) -> String {
    krate
        .trim_start_matches("./")
        .trim_end_matches('/')
        .to_string()
}

/// The `members` of the root `Cargo.toml`, read by hand (xtask has no toml
/// parser: anyhow and std only).
fn workspace_members(root: &Path) -> Result<Vec<String>> {
    let manifest = std::fs::read_to_string(root.join("Cargo.toml"))
        .context("layers: reading the workspace Cargo.toml")?;
    let start = manifest
        .find("members")
        .and_then(|i| manifest[i..].find('[').map(|j| i + j + 1))
        .context("layers: no `members = [` in the workspace Cargo.toml")?;
    let end = manifest[start..]
        .find(']')
        .map(|j| start + j)
        .context("layers: `members` list not closed")?;
    let members = manifest[start..end]
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(|l| l.split(','))
        .map(|s| s.trim().trim_matches('"'))
        .filter(|s| !s.is_empty())
        .map(normalise)
        .collect();
    Ok(members)
}

/// Sorted by name, as `modgraph.py` prints them.
fn names<'a>(modules: impl IntoIterator<Item = &'a ModPath>) -> String {
    let mut n: Vec<String> = modules.into_iter().map(|m| name(m)).collect();
    n.sort();
    n.join(", ")
}

fn name(m: &[String]) -> String {
    if m.is_empty() {
        "crate".to_string()
    } else {
        m.join("::")
    }
}

/// The import graph, its cycles and the long files of the crate whose
/// sources are under `src`.
pub fn analyse(src: &Path) -> Result<Analysis> {
    let files = rust_files(src)?;
    // Each file's module path and its text without comments and strings.
    let mut all: Vec<(PathBuf, Option<ModPath>, String)> = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).with_context(|| format!("{}", f.display()))?;
        all.push((f.clone(), module_path(src, f), strip_comments(&text)));
    }
    // lib.rs and main.rs are both the root: the root's imports of other
    // modules are all parent -> descendant, never counted, so one will do.
    let mut modules: BTreeMap<ModPath, (PathBuf, String)> = BTreeMap::new();
    for (f, m, text) in &all {
        if let Some(m) = m {
            modules
                .entry(m.clone())
                .or_insert_with(|| (f.clone(), text.clone()));
        }
    }
    // Test code: tests.rs, tests/ directories, `#[cfg(test)] mod x;`.
    let mut test_mods: BTreeSet<ModPath> = BTreeSet::new();
    for (m, (f, text)) in &modules {
        if is_test_file(src, f) {
            test_mods.insert(m.clone());
        }
        for child in cfg_test_blocks(text).into_iter().filter_map(|b| b.declared) {
            let mut c = m.clone();
            c.push(child);
            test_mods.insert(c);
        }
    }
    let is_test = |m: &ModPath| test_mods.iter().any(|t| m.starts_with(t));

    let known: BTreeSet<ModPath> = modules.keys().cloned().collect();
    let mut analysis = Analysis {
        modules: known.len(),
        ..Analysis::default()
    };
    for (m, (_, text)) in &modules {
        if is_test(m) {
            continue;
        }
        let code = cut_tests(text);
        for path in use_paths(&code).into_iter().chain(keyword_paths(&code)) {
            if let Some(target) = resolve(m, &path, &known) {
                analysis.edges.entry(m.clone()).or_default().insert(target);
            }
        }
    }
    for (f, m, text) in &all {
        if is_test_file(src, f) || m.as_ref().is_some_and(&is_test) {
            continue;
        }
        let lines = non_test_lines(text);
        if lines > MAX_LINES {
            analysis.long_files.push((f.clone(), lines));
        }
    }
    analysis.long_files.sort();
    analysis.cycles = cycles(&known, &analysis.edges);
    Ok(analysis)
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).with_context(|| format!("{}", d.display()))? {
            let p = entry?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// `a/b.rs` and `a/b/mod.rs` are `a::b`, `lib.rs`/`main.rs` the root;
/// `None` for `src/bin/*`, which are crates of their own.
fn module_path(src: &Path, file: &Path) -> Option<ModPath> {
    let rel = file.strip_prefix(src).ok()?.with_extension("");
    let mut parts: ModPath = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.first().is_some_and(|p| p == "bin") {
        return None;
    }
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    if parts == ["lib"] || parts == ["main"] {
        parts.clear();
    }
    Some(parts)
}

fn is_test_file(src: &Path, file: &Path) -> bool {
    let rel = file.strip_prefix(src).unwrap_or(file);
    rel.file_name().is_some_and(|n| n == "tests.rs")
        || rel
            .parent()
            .is_some_and(|p| p.components().any(|c| c.as_os_str() == "tests"))
}

/// The module `path` (as written in `module`) names: the longest prefix
/// that is a known module, if it is another module and not a descendant.
fn resolve(module: &ModPath, path: &str, known: &BTreeSet<ModPath>) -> Option<ModPath> {
    let mut segs: Vec<&str> = path.split("::").map(str::trim).collect();
    let mut target: ModPath = match segs.first().copied() {
        Some("crate") => {
            segs.remove(0);
            Vec::new()
        }
        Some("super") => {
            // A file module's `super` is its parent.
            let mut base = module.clone();
            while segs.first() == Some(&"super") {
                base.pop();
                segs.remove(0);
            }
            base
        }
        Some("self") => {
            segs.remove(0);
            module.clone()
        }
        _ => return None,
    };
    for s in segs {
        let mut cand = target.clone();
        cand.push(s.to_string());
        if !known.contains(&cand) {
            break;
        }
        target = cand;
    }
    let own = target == *module || target.starts_with(module);
    (!own && known.contains(&target)).then_some(target)
}

/// The import cycles: strongly connected sets of sibling modules (an edge
/// u -> v counts between the children of their lowest common ancestor
/// that contain them; child -> ancestor edges are left out).
fn cycles(
    known: &BTreeSet<ModPath>,
    edges: &BTreeMap<ModPath, BTreeSet<ModPath>>,
) -> Vec<Vec<(ModPath, Vec<ModPath>)>> {
    let mut sib: BTreeMap<ModPath, BTreeSet<ModPath>> = BTreeMap::new();
    for (u, targets) in edges {
        for v in targets {
            let k = u.iter().zip(v).take_while(|(a, b)| a == b).count();
            if k == u.len() || k == v.len() {
                continue;
            }
            sib.entry(u[..=k].to_vec())
                .or_default()
                .insert(v[..=k].to_vec());
        }
    }
    let nodes: BTreeSet<ModPath> = known.iter().chain(sib.keys()).cloned().collect();
    let mut out = Vec::new();
    for comp in strongly_connected(&nodes, &sib) {
        if comp.len() < 2 {
            continue;
        }
        let members: BTreeSet<&ModPath> = comp.iter().collect();
        let mut cycle: Vec<(ModPath, Vec<ModPath>)> = comp
            .iter()
            .map(|m| {
                let within = sib
                    .get(m)
                    .into_iter()
                    .flatten()
                    .filter(|t| members.contains(t))
                    .cloned()
                    .collect();
                (m.clone(), within)
            })
            .collect();
        cycle.sort();
        out.push(cycle);
    }
    out.sort();
    out
}

/// Tarjan's strongly connected components.
fn strongly_connected(
    nodes: &BTreeSet<ModPath>,
    edges: &BTreeMap<ModPath, BTreeSet<ModPath>>,
) -> Vec<Vec<ModPath>> {
    struct Tarjan<'a> {
        edges: &'a BTreeMap<ModPath, BTreeSet<ModPath>>,
        index: BTreeMap<&'a ModPath, usize>,
        low: BTreeMap<&'a ModPath, usize>,
        stack: Vec<&'a ModPath>,
        on_stack: BTreeSet<&'a ModPath>,
        out: Vec<Vec<ModPath>>,
    }
    impl<'a> Tarjan<'a> {
        fn visit(&mut self, v: &'a ModPath) {
            let i = self.index.len();
            self.index.insert(v, i);
            self.low.insert(v, i);
            self.stack.push(v);
            self.on_stack.insert(v);
            let edges = self.edges;
            for w in edges.get(v).into_iter().flatten() {
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if self.on_stack.contains(w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut comp = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack.remove(w);
                    comp.push(w.clone());
                    if w == v {
                        break;
                    }
                }
                self.out.push(comp);
            }
        }
    }
    let mut t = Tarjan {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in nodes {
        if !t.index.contains_key(v) {
            t.visit(v);
        }
    }
    t.out
}

fn is_word(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The text without comments, with every string literal as `""` and every
/// char literal as `' '`; line breaks inside them are kept, so lines still
/// count as in the file.
fn strip_comments(s: &str) -> String {
    let c: Vec<char> = s.chars().collect();
    let n = c.len();
    let at = |i: usize, pat: &str| {
        pat.chars()
            .enumerate()
            .all(|(k, p)| c.get(i + k) == Some(&p))
    };
    let newlines = |from: usize, to: usize| {
        "\n".repeat(c[from..to.min(n)].iter().filter(|&&x| x == '\n').count())
    };
    let mut out = String::with_capacity(s.len());
    let mut i = 0;
    while i < n {
        if at(i, "//") {
            while i < n && c[i] != '\n' {
                i += 1;
            }
            continue;
        }
        if at(i, "/*") {
            let start = i;
            let mut depth = 1;
            i += 2;
            while i < n && depth > 0 {
                if at(i, "/*") {
                    depth += 1;
                    i += 2;
                } else if at(i, "*/") {
                    depth -= 1;
                    i += 2;
                } else {
                    i += 1;
                }
            }
            out.push_str(&newlines(start, i));
            continue;
        }
        let starts_word = i == 0 || !is_word(c[i - 1]);
        if starts_word && (c[i] == 'r' || c[i] == 'b') {
            // A raw string: b?r#*"
            let mut j = i;
            if c[j] == 'b' {
                j += 1;
            }
            if c.get(j) == Some(&'r') {
                j += 1;
                let hashes = c[j..].iter().take_while(|&&x| x == '#').count();
                j += hashes;
                if c.get(j) == Some(&'"') {
                    let close: String = std::iter::once('"')
                        .chain("#".repeat(hashes).chars())
                        .collect();
                    let start = i;
                    let mut k = j + 1;
                    while k < n && !at(k, &close) {
                        k += 1;
                    }
                    i = (k + close.len()).min(n);
                    out.push_str("\"\"");
                    out.push_str(&newlines(start, i));
                    continue;
                }
            }
        }
        if c[i] == '"' {
            let start = i;
            i += 1;
            while i < n && c[i] != '"' {
                i += if c[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
            out.push_str(&newlines(start, i));
            continue;
        }
        if c[i] == '\'' {
            // 'x' or an escape such as '\n' or '\u{1F600}'; a lifetime has
            // no closing quote right after one character.
            let len = if c.get(i + 1) == Some(&'\\') {
                // The escaped character, then anything up to the quote.
                c.get(i + 3..)
                    .and_then(|rest| rest.iter().position(|&x| x == '\''))
                    .map(|p| p + 4)
            } else if c.get(i + 2) == Some(&'\'')
                && c.get(i + 1).is_some_and(|&x| x != '\\' && x != '\'')
            {
                Some(3)
            } else {
                None
            };
            if let Some(len) = len {
                i += len;
                out.push_str("' '");
                continue;
            }
        }
        out.push(c[i]);
        i += 1;
    }
    out
}

/// A `#[cfg(test)] mod name` in stripped text: where it starts and ends
/// (past its `}` or `;`), and the name when it is a `mod name;` declaration.
#[derive(Debug, PartialEq, Eq)]
struct TestBlock {
    start: usize,
    end: usize,
    declared: Option<String>,
}

fn cfg_test_blocks(text: &str) -> Vec<TestBlock> {
    const ATTR: &str = "#[cfg(test)]";
    let b = text.as_bytes();
    let skip_ws = |mut i: usize| {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        i
    };
    let word = |i: usize, w: &str| {
        text[i..].starts_with(w) && !text[i + w.len()..].starts_with(|ch: char| is_word(ch))
    };
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(off) = text[from..].find(ATTR) {
        let start = from + off;
        from = start + ATTR.len();
        let mut i = skip_ws(from);
        if word(i, "pub") {
            i = skip_ws(i + 3);
            if b.get(i) == Some(&b'(') {
                match text[i..].find(')') {
                    Some(p) => i = skip_ws(i + p + 1),
                    None => continue,
                }
            }
        }
        if !word(i, "mod") {
            continue;
        }
        i = skip_ws(i + 3);
        let name_len = text[i..]
            .find(|ch: char| !is_word(ch))
            .unwrap_or(text.len() - i);
        if name_len == 0 {
            continue;
        }
        let name = text[i..i + name_len].to_string();
        i = skip_ws(i + name_len);
        match b.get(i) {
            Some(b';') => out.push(TestBlock {
                start,
                end: i + 1,
                declared: Some(name),
            }),
            Some(b'{') => {
                let mut depth = 1;
                let mut j = i + 1;
                while j < b.len() && depth > 0 {
                    match b[j] {
                        b'{' => depth += 1,
                        b'}' => depth -= 1,
                        _ => {}
                    }
                    j += 1;
                }
                out.push(TestBlock {
                    start,
                    end: j,
                    declared: None,
                });
                from = j;
            }
            _ => {}
        }
    }
    out
}

/// Stripped text without its inline `#[cfg(test)] mod name { .. }` blocks.
fn cut_tests(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut at = 0;
    for blk in cfg_test_blocks(text)
        .into_iter()
        .filter(|b| b.declared.is_none())
    {
        out.push_str(&text[at..blk.start]);
        at = blk.end;
    }
    out.push_str(&text[at..]);
    out
}

/// Lines of the (stripped, line-preserving) text outside its inline
/// `#[cfg(test)] mod name { .. }` blocks.
fn non_test_lines(text: &str) -> usize {
    let tests: usize = cfg_test_blocks(text)
        .into_iter()
        .filter(|b| b.declared.is_none())
        .map(|b| text[b.start..b.end].matches('\n').count() + 1)
        .sum();
    text.lines().count().saturating_sub(tests)
}

/// The paths of every `use` declaration, its trees expanded.
fn use_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(off) = text[from..].find("use") {
        let i = from + off;
        from = i + 3;
        let before_ok = text[..i].chars().next_back().is_none_or(|ch| !is_word(ch));
        let after_ws = text[from..].starts_with(|ch: char| ch.is_whitespace());
        if !(before_ok && after_ws) {
            continue;
        }
        let Some(end) = text[from..].find(';') else {
            break;
        };
        out.extend(expand_use(&text[from..from + end]));
        from += end + 1;
    }
    out
}

/// `a::{b, c::{d, e as f}}` -> `a::b`, `a::c::d`, `a::c::e`.
fn expand_use(tree: &str) -> Vec<String> {
    let tree = tree.trim();
    if let Some(open) = tree.find("::{") {
        let prefix = &tree[..open];
        let is_prefix = prefix.chars().all(|ch| is_word(ch) || ch == ':');
        if is_prefix && tree.ends_with('}') {
            let inner = &tree[open + 3..tree.len() - 1];
            let mut items = Vec::new();
            let (mut depth, mut cur) = (0, String::new());
            for ch in inner.chars() {
                match ch {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    _ => {}
                }
                if ch == ',' && depth == 0 {
                    items.push(std::mem::take(&mut cur));
                } else {
                    cur.push(ch);
                }
            }
            items.push(cur);
            return items
                .iter()
                .map(|it| it.trim())
                .filter(|it| !it.is_empty())
                .flat_map(expand_use)
                .map(|sub| {
                    if prefix.is_empty() {
                        sub
                    } else {
                        format!("{prefix}::{sub}")
                    }
                })
                .collect();
        }
    }
    vec![tree.split(" as ").next().unwrap_or("").trim().to_string()]
}

/// Every `crate::a::b`, `super::x`, `self::y` path in the code (at least
/// one segment after the keyword).
fn keyword_paths(text: &str) -> Vec<String> {
    let c: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        let boundary = i == 0 || !is_word(c[i - 1]);
        let kw = ["crate", "super", "self"].into_iter().find(|k| {
            boundary
                && k.chars()
                    .enumerate()
                    .all(|(j, ch)| c.get(i + j) == Some(&ch))
        });
        let Some(kw) = kw else {
            i += 1;
            continue;
        };
        let mut j = i + kw.len();
        let mut segments = 0;
        while c.get(j) == Some(&':') && c.get(j + 1) == Some(&':') {
            let len = c[j + 2..].iter().take_while(|&&ch| is_word(ch)).count();
            if len == 0 {
                break;
            }
            j += 2 + len;
            segments += 1;
        }
        if segments > 0 {
            out.push(c[i..j].iter().collect());
            i = j;
        } else {
            i += kw.len();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A crate source tree in a fresh temporary directory.
    struct Fixture(PathBuf);

    impl Fixture {
        fn new(name: &str, files: &[(&str, &str)]) -> Self {
            let dir = std::env::temp_dir().join(format!(
                "xtask-layers-{name}-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            for (path, text) in files {
                let p = dir.join(path);
                std::fs::create_dir_all(p.parent().unwrap()).unwrap();
                std::fs::write(p, text).unwrap();
            }
            Fixture(dir)
        }
    }

    impl Drop for Fixture {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn m(path: &str) -> ModPath {
        path.split("::").map(str::to_string).collect()
    }

    #[test]
    fn a_cycle_between_siblings_is_found() {
        let f = Fixture::new(
            "cycle",
            &[
                ("lib.rs", "mod a;\nmod b;\nmod c;\n"),
                ("a.rs", "use crate::b::B;\npub struct A;\n"),
                ("b.rs", "pub struct B(pub super::c::C);\n"),
                // Through a submodule of `c`: counts as `c -> a`.
                ("c/mod.rs", "mod deep;\npub struct C;\n"),
                ("c/deep.rs", "use crate::{a::A, b};\n"),
            ],
        );
        let a = analyse(&f.0).unwrap();
        assert_eq!(a.cycles.len(), 1, "{:?}", a.cycles);
        let members: Vec<ModPath> = a.cycles[0].iter().map(|(m, _)| m.clone()).collect();
        assert_eq!(members, [m("a"), m("b"), m("c")]);
        assert_eq!(a.cycles[0][2].1, [m("a"), m("b")]);
        assert_eq!(a.modules, 5);
    }

    #[test]
    fn a_layered_crate_is_clean() {
        let f = Fixture::new(
            "clean",
            &[
                ("lib.rs", "pub mod low;\npub mod high;\npub use high::H;\n"),
                ("low.rs", "pub struct L;\n// use crate::high;\n"),
                // A parent using its child and a child its parent are fine.
                (
                    "high/mod.rs",
                    "mod part;\nuse self::part::P;\nuse crate::low::{self, L};\npub struct H(P, L);\n",
                ),
                ("high/part.rs", "use super::H;\npub struct P;\nconst S: &str = \"crate::high\";\n"),
            ],
        );
        let a = analyse(&f.0).unwrap();
        assert!(a.cycles.is_empty(), "{:?}", a.cycles);
        assert!(a.long_files.is_empty());
        assert_eq!(a.edges.get(&m("high")), Some(&BTreeSet::from([m("low")])));
        // Neither the comment nor the string is an import.
        assert_eq!(a.edges.get(&m("low")), None);
    }

    #[test]
    fn test_code_is_ignored() {
        let long: String = "fn f() {}\n".repeat(MAX_LINES - 5);
        let tests_block = format!(
            "#[cfg(test)]\nmod tests {{\n    use crate::b;\n{}}}\n",
            "// x\n".repeat(40)
        );
        let f = Fixture::new(
            "tests",
            &[
                ("lib.rs", "mod a;\nmod b;\n#[cfg(test)]\nmod helpers;\n"),
                (
                    "a.rs",
                    &format!("{long}#[cfg(test)]\nmod tests;\n{tests_block}"),
                ),
                ("a/tests.rs", &format!("use crate::b;\n{long}{long}")),
                ("b.rs", "use crate::a;\n"),
                ("helpers.rs", &format!("use crate::{{a, b}};\n{long}{long}")),
                ("x/tests/big.rs", &format!("use crate::b;\n{long}{long}")),
            ],
        );
        let a = analyse(&f.0).unwrap();
        // `a` uses `b` only in tests: no cycle, and its inline tests do not
        // count towards its length; the test files are not checked at all.
        assert!(a.cycles.is_empty(), "{:?}", a.cycles);
        assert!(a.long_files.is_empty(), "{:?}", a.long_files);
        assert_eq!(a.edges.get(&m("a")), None);
        assert_eq!(a.edges.get(&m("b")), Some(&BTreeSet::from([m("a")])));
    }

    #[test]
    fn long_files_are_listed() {
        let long: String = "fn f() {}\n".repeat(MAX_LINES + 1);
        let f = Fixture::new(
            "long",
            &[
                ("lib.rs", "mod a;\n"),
                ("a.rs", &long),
                ("bin/tool.rs", &long),
            ],
        );
        let a = analyse(&f.0).unwrap();
        let names: Vec<String> = a
            .long_files
            .iter()
            .map(|(p, n)| format!("{}:{n}", p.strip_prefix(&f.0).unwrap().display()))
            .collect();
        assert_eq!(names, ["a.rs:1001", "bin/tool.rs:1001"]);
    }

    #[test]
    fn use_trees_are_expanded() {
        assert_eq!(
            expand_use("crate::a::{self, b::{C, D as E}, f}"),
            [
                "crate::a::self",
                "crate::a::b::C",
                "crate::a::b::D",
                "crate::a::f"
            ]
        );
        assert_eq!(expand_use("super::x as y"), ["super::x"]);
        assert_eq!(
            use_paths("pub(crate) use crate::a;\nfn user() {}\nuse\n  super::{b,\n c};"),
            ["crate::a", "super::b", "super::c"]
        );
    }

    #[test]
    fn comments_strings_and_chars_are_blanked_lines_kept() {
        let s = "a // crate::x\n/* crate::y\n /* nested */ */ b \"crate::z\\\"\" 'c' '\\'' r#\"crate::w\"# 'life\n";
        let t = strip_comments(s);
        assert!(!t.contains("crate::"), "{t}");
        assert_eq!(t.matches('\n').count(), s.matches('\n').count());
        assert!(t.contains("'life"), "{t}");
        assert_eq!(
            keyword_paths("$crate::wire::ser(x); pub(super) fn f() { self::g::h(); super::k }"),
            ["crate::wire::ser", "self::g::h", "super::k"]
        );
    }

    #[test]
    fn members_are_read_from_the_workspace_manifest() {
        let members = workspace_members(&workspace_root()).unwrap();
        assert!(members.iter().any(|m| m == "xtask"), "{members:?}");
        assert!(members.iter().any(|m| m == "protocol"), "{members:?}");
    }
}
