//! The shape of the crates, read from their sources (docs/ARCHITECTURE.md):
//!
//! - no two modules of a folder use each other, directly or round a loop, and the
//!   trainer's top-level modules are layers, each using only those before it
//!   (`trainer/src/lib.rs`). A module may use its own ancestors' items (the
//!   `dpi_epoch` used by `train/recipe/linear.rs`), which is how a folder's `mod.rs` and its files
//!   work together, not an arrow back up. Paths are read from `crate::`, `super::`
//!   and `self::` in code (comments skipped), so a dependency through a glob or a
//!   re-export is not seen; the crates have none;
//! - one module style: a folder holds its module's `mod.rs`;
//! - no function of library code is over 80 lines without a comment above it that
//!   starts "Over 80 lines" and says why.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The trainer's layers, bottom first.
const TRAINER_LAYERS: &[&str] =
    &["io", "config", "fit", "light", "scene", "train", "export", "eval", "cli", "fuzz_harness"];

type ModulePath = Vec<String>;

/// Every module file of a crate's `src`, by module path (`lib.rs` is the root).
fn module_files(src: &Path) -> BTreeMap<ModulePath, PathBuf> {
    fn walk(dir: &Path, prefix: &[String], out: &mut BTreeMap<ModulePath, PathBuf>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for path in entries {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if path.is_dir() {
                let mut inner = prefix.to_vec();
                inner.push(name);
                walk(&path, &inner, out);
            } else if let Some(stem) = name.strip_suffix(".rs") {
                let mut module = prefix.to_vec();
                match stem {
                    "mod" => {}
                    "lib" if prefix.is_empty() => {}
                    "main" if prefix.is_empty() => continue,
                    _ => module.push(stem.to_string()),
                }
                out.insert(module, path);
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, &[], &mut out);
    out
}

/// The source without its tests: a file compiled only for tests (`#![cfg(test)]`, such
/// as the test recipe) and a file's test module (`#[cfg(test)]` then `mod`, at its end)
/// may reach any layer, to check the crate end to end.
fn library_code(source: &str) -> String {
    let lines: Vec<&str> = source.lines().collect();
    if lines.iter().any(|l| l.trim() == "#![cfg(test)]") {
        return String::new();
    }
    let end = (0..lines.len())
        .find(|&i| {
            lines[i].trim() == "#[cfg(test)]"
                && lines
                    .get(i + 1)
                    .is_some_and(|next| next.trim_start().trim_start_matches("pub(crate) ").starts_with("mod "))
        })
        .unwrap_or(lines.len());
    lines[..end].join("\n")
}

/// The source without its comments (doc links are not dependencies).
fn code_of(source: &str) -> String {
    source.lines().map(|line| line.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// Paths the code names from `crate::`, `super::` or `self::`, as module paths from
/// the root (brace groups after `crate::` expanded one level).
fn referenced_paths(code: &str, module: &[String]) -> Vec<ModulePath> {
    let code = code.as_bytes();
    let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let ident = |at: usize| -> (String, usize) {
        let end = code[at..].iter().position(|&b| !word(b)).map_or(code.len(), |e| at + e);
        (String::from_utf8_lossy(&code[at..end]).into_owned(), end)
    };
    let mut found = Vec::new();
    let mut at = 0;
    while at < code.len() {
        let boundary = at == 0 || !(word(code[at - 1]) || code[at - 1] == b':');
        let start = [&b"crate::"[..], b"super::", b"self::"].into_iter().find(|p| code[at..].starts_with(p));
        let Some(start) = start.filter(|_| boundary) else {
            at += 1;
            continue;
        };
        // Where the path begins, as a module path from the root.
        let mut base: ModulePath = match start {
            b"crate::" => Vec::new(),
            b"self::" => module.to_vec(),
            // A folder's `mod.rs` is the folder's module, so `super` is one up for both.
            _ => module[..module.len().saturating_sub(1)].to_vec(),
        };
        let mut cursor = at + start.len();
        while code[cursor..].starts_with(b"super::") {
            base.pop();
            cursor += b"super::".len();
        }
        // Segments up to a brace group or the path's end.
        loop {
            let (segment, end) = ident(cursor);
            if segment.is_empty() || !code[end..].starts_with(b"::") {
                if !segment.is_empty() {
                    base.push(segment);
                    cursor = end;
                }
                break;
            }
            base.push(segment);
            cursor = end + 2;
        }
        if code[cursor..].starts_with(b"{") {
            // One level of a brace group: each item's first segment.
            let close = code[cursor..].iter().position(|&b| b == b'}').map_or(code.len(), |e| cursor + e);
            for item in String::from_utf8_lossy(&code[cursor + 1..close]).split(',') {
                let first = item.trim().split("::").next().unwrap_or("").trim();
                if !first.is_empty() && first != "self" {
                    let mut path = base.clone();
                    path.push(first.to_string());
                    found.push(path);
                }
            }
            at = close;
            continue;
        }
        let path = base;
        found.push(path);
        at = cursor.max(at + 1);
    }
    found
}

/// The longest prefix of `path` that is a module of the crate.
fn module_of(path: &[String], modules: &BTreeMap<ModulePath, PathBuf>) -> ModulePath {
    (0..=path.len()).rev().map(|n| path[..n].to_vec()).find(|p| modules.contains_key(p)).unwrap_or_default()
}

/// Edges between sibling modules: `(folder, from, to)`, each with the file that makes it.
fn sibling_edges(src: &Path) -> BTreeMap<(ModulePath, String, String), PathBuf> {
    let modules = module_files(src);
    let mut edges = BTreeMap::new();
    for (module, file) in &modules {
        let source = std::fs::read_to_string(file).unwrap();
        for path in referenced_paths(&code_of(&library_code(&source)), module) {
            let target = module_of(&path, &modules);
            let common = module.iter().zip(&target).take_while(|(a, b)| a == b).count();
            // An ancestor's items, the module itself, or a parent using its child.
            if common == target.len() || common == module.len() {
                continue;
            }
            let key = (module[..common].to_vec(), module[common].clone(), target[common].clone());
            edges.entry(key).or_insert_with(|| file.clone());
        }
    }
    edges
}

/// A loop among the siblings of one folder, if there is one.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        stack.push(node.to_string());
        for next in edges.get(node).into_iter().flatten() {
            match state.get(next.as_str()) {
                Some(1) => {
                    let from = stack.iter().position(|n| n == next).unwrap();
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                Some(_) => {}
                None => {
                    if let Some(cycle) = visit(next, edges, state, stack) {
                        return Some(cycle);
                    }
                }
            }
        }
        stack.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in edges.keys() {
        if !state.contains_key(node.as_str())
            && let Some(cycle) = visit(node, edges, &mut state, &mut Vec::new())
        {
            return Some(cycle);
        }
    }
    None
}

fn crate_src(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(name).join("src")
}

/// A file as the workspace names it.
fn shown(file: &Path) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    file.strip_prefix(&root).unwrap_or(file).display().to_string()
}

/// Every folder's sibling graph of the crate, with its loops named.
fn cycles(src: &Path) -> Vec<String> {
    let mut by_folder: BTreeMap<ModulePath, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    let edges = sibling_edges(src);
    for (folder, from, to) in edges.keys() {
        by_folder.entry(folder.clone()).or_default().entry(from.clone()).or_default().insert(to.clone());
    }
    let mut problems = Vec::new();
    for (folder, graph) in &by_folder {
        if let Some(cycle) = find_cycle(graph) {
            let files: Vec<String> =
                cycle.windows(2).map(|w| shown(&edges[&(folder.clone(), w[0].clone(), w[1].clone())])).collect();
            problems.push(format!(
                "{}: {} use each other ({})",
                if folder.is_empty() { "crate root".to_string() } else { folder.join("::") },
                cycle.join(" -> "),
                files.join(", ")
            ));
        }
    }
    problems
}

#[test]
fn no_modules_of_a_folder_use_each_other() {
    for name in ["format", "runtime", "runtime/gpu", "runtime/ffi", "trainer"] {
        let problems = cycles(&crate_src(name));
        assert!(problems.is_empty(), "{name}:\n{}", problems.join("\n"));
    }
}

#[test]
fn the_trainers_top_modules_are_layers() {
    let src = crate_src("trainer");
    let top: BTreeSet<String> = module_files(&src).keys().filter(|m| m.len() == 1).map(|m| m[0].clone()).collect();
    let declared: BTreeSet<String> = TRAINER_LAYERS.iter().map(|s| s.to_string()).collect();
    assert_eq!(top, declared, "the layers listed here are the trainer's top modules");
    let rank = |m: &str| TRAINER_LAYERS.iter().position(|l| *l == m).unwrap();
    let upward: Vec<String> = sibling_edges(&src)
        .iter()
        .filter(|((folder, from, to), _)| folder.is_empty() && rank(to) > rank(from))
        .map(|((_, from, to), file)| format!("{from} uses {to}, a layer above it ({})", shown(file)))
        .collect();
    assert!(upward.is_empty(), "{}", upward.join("\n"));
}

/// Library sources: every crate's `src`, the engine example's included.
const LIBRARY_SOURCES: &[&str] = &["format", "runtime", "runtime/gpu", "runtime/ffi", "trainer", "examples/engine"];

/// The longest function a file may hold without saying why.
const MAX_FUNCTION_LINES: usize = 80;

/// Functions of `source` (before its tests) over the limit with no reason above them:
/// `(first line, lines)`. A function ends at the first `}` at its own indentation.
fn long_functions(source: &str) -> Vec<(usize, usize)> {
    let lines: Vec<&str> = source.lines().take_while(|l| l.trim() != "#[cfg(test)]").collect();
    let mut found = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        let indent = &line[..line.len() - line.trim_start().len()];
        let head = line.trim_start();
        let head = head.strip_prefix("pub(crate) ").or_else(|| head.strip_prefix("pub(super) ")).unwrap_or(head);
        let head = head.strip_prefix("pub ").unwrap_or(head);
        let head = head.strip_prefix("const ").unwrap_or(head);
        let head = head.strip_prefix("unsafe ").unwrap_or(head);
        let head = head.strip_prefix("extern \"C\" ").unwrap_or(head);
        if !head.starts_with("fn ") || line.trim_end().ends_with(';') {
            i += 1;
            continue;
        }
        let close = format!("{indent}}}");
        let end = (i..lines.len()).find(|&j| lines[j].trim_end() == close).unwrap_or(lines.len() - 1);
        let length = end - i + 1;
        let reason = lines[i.saturating_sub(4)..i].iter().any(|l| l.trim_start().starts_with("// Over 80 lines"));
        if length > MAX_FUNCTION_LINES && !reason {
            found.push((i + 1, length));
        }
        i = end + 1;
    }
    found
}

#[test]
fn no_long_function_without_a_reason() {
    let mut problems = Vec::new();
    for name in LIBRARY_SOURCES {
        for file in module_files(&crate_src(name)).values() {
            for (line, length) in long_functions(&std::fs::read_to_string(file).unwrap()) {
                problems.push(format!("{}:{line}: {length} lines", shown(file)));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "functions over {MAX_FUNCTION_LINES} lines; split them, or say why in a comment above that starts \"// Over 80 lines\":\n{}",
        problems.join("\n")
    );
}

/// One module style: a module with submodules is a folder with its `mod.rs`, never a
/// file beside a folder of the same name.
#[test]
fn folders_hold_their_own_mod_rs() {
    fn walk(dir: &Path, problems: &mut Vec<String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                if path.with_extension("rs").exists() {
                    problems.push(format!("{} beside {}", shown(&path.with_extension("rs")), shown(&path)));
                }
                walk(&path, problems);
            }
        }
    }
    let mut problems = Vec::new();
    for name in LIBRARY_SOURCES {
        walk(&crate_src(name), &mut problems);
    }
    assert!(problems.is_empty(), "move the file into its folder as mod.rs:\n{}", problems.join("\n"));
}

/// The reader of functions counts to the closing brace and honours a reason.
#[test]
fn the_function_reader_counts_lines() {
    let body = |n: usize| (0..n).map(|_| "    let x = 1;\n").collect::<String>();
    let long = format!("fn a() {{\n{}}}\n\nfn b() {{\n}}\n", body(85));
    assert_eq!(long_functions(&long), vec![(1, 87)]);
    let excused = format!("// Over 80 lines: a table.\nfn a() {{\n{}}}\n", body(85));
    assert!(long_functions(&excused).is_empty());
    let short = format!("impl X {{\n    pub fn a() {{\n{}    }}\n}}\n", body(70));
    assert!(long_functions(&short).is_empty());
}

/// The reader of paths sees what the tests rely on: a loop is found, `super` resolves.
#[test]
fn the_path_reader_finds_a_loop() {
    let paths = referenced_paths(
        "use super::checkpoint::EpochReport; use crate::fit::{coded, mlp::Adam};",
        &["train".into(), "neural".into()],
    );
    assert_eq!(
        paths,
        vec![
            vec!["train".to_string(), "checkpoint".into(), "EpochReport".into()],
            vec!["fit".to_string(), "coded".into()],
            vec!["fit".to_string(), "mlp".into()],
        ]
    );
    let mut graph = BTreeMap::new();
    graph.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    graph.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    graph.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&graph), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    graph.get_mut("c").unwrap().clear();
    assert_eq!(find_cycle(&graph), None);
}

/// The crates an engine embeds, whose doc comments an engine's programmers read.
const EMBEDDED_SOURCES: &[&str] = &["format", "runtime", "runtime/ffi", "runtime/gpu"];

/// Sizes that doc comments may give because they are the types' own (held by
/// `runtime/tests/runtime_hostile.rs`): the stack bound, the scratch and the light.
const STRUCTURAL_SIZES: &[&str] = &["32 KB", "110 KB", "15 KB"];

/// Figures with units in a doc comment line: times, percentages, speed-ups, and sizes
/// other than [`STRUCTURAL_SIZES`].
fn measured_figures(line: &str) -> Vec<String> {
    let bytes = line.as_bytes();
    let mut found = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let starts_number = bytes[i].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_alphanumeric());
        if !starts_number {
            i += 1;
            continue;
        }
        let mut end = i;
        while end < bytes.len()
            && (bytes[end].is_ascii_digit()
                || (matches!(bytes[end], b'.' | b',') && bytes.get(end + 1).is_some_and(u8::is_ascii_digit)))
        {
            end += 1;
        }
        let rest = &line[end..];
        let unit = rest.strip_prefix(' ').unwrap_or(rest);
        let word: String = unit.chars().take_while(|c| c.is_alphanumeric() || *c == 'µ').collect();
        let figure = format!("{} {word}", &line[i..end]);
        let time = ["ns", "µs", "us", "ms", "seconds", "minutes", "hours"].contains(&word.as_str());
        let size = ["KB", "MB", "GB", "KiB", "MiB", "GiB"].contains(&word.as_str());
        let speedup = word == "x" && ["faster", "slower"].iter().any(|w| unit[1..].trim_start().starts_with(w));
        if rest.starts_with('%') {
            found.push(format!("{}%", &line[i..end]));
        } else if time || speedup || (size && !STRUCTURAL_SIZES.contains(&figure.as_str())) {
            found.push(figure);
        }
        i = end.max(i + 1);
    }
    found
}

/// Measurements live in docs/ (each with its command and commit), not in the doc
/// comments of the crates an engine embeds, where they go stale unseen. Bounds that
/// tests hold are said in the tests; a module's tests are not read here.
#[test]
fn no_measurement_in_the_embedded_crates_doc_comments() {
    let mut problems = Vec::new();
    for name in EMBEDDED_SOURCES {
        for file in module_files(&crate_src(name)).values() {
            let source = std::fs::read_to_string(file).unwrap();
            for (number, line) in source.lines().enumerate().take_while(|(_, l)| l.trim() != "#[cfg(test)]") {
                let text = line.trim_start();
                if text.starts_with("///") || text.starts_with("//!") {
                    for figure in measured_figures(text) {
                        problems.push(format!("{}:{}: {figure}", shown(file), number + 1));
                    }
                }
            }
        }
    }
    assert!(
        problems.is_empty(),
        "measurements in doc comments; move them to docs/ and link there:\n{}",
        problems.join("\n")
    );
}

#[test]
fn the_figure_reader_finds_measurements() {
    assert_eq!(
        measured_figures("/// took 0.86 ms, 1.5x faster, within 2.5% and 178 KB"),
        ["0.86 ms", "1.5 x", "2.5%", "178 KB"]
    );
    assert!(measured_figures("/// a 2 x 2 block on a 32 KB stack at N = 128, 1/32 of a texel").is_empty());
}

/// Every public type of the workspace's crates (their sources, tests, benches and
/// examples), by name, with where each is declared.
fn public_types() -> BTreeMap<String, Vec<String>> {
    fn walk(dir: &Path, out: &mut BTreeMap<String, Vec<String>>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if path.is_dir() && !["target", "node_modules"].contains(&name.as_str()) {
                walk(&path, out);
            } else if name.ends_with(".rs") {
                for (number, line) in std::fs::read_to_string(&path).unwrap().lines().enumerate() {
                    let words: Vec<&str> = line.split_whitespace().take(3).collect();
                    if let ["pub", "struct" | "enum" | "type" | "trait" | "union", declared] = words[..] {
                        let ident: String = declared.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                        // A macro's `$name` is not a name.
                        if !ident.is_empty() {
                            out.entry(ident).or_default().push(format!("{}:{}", shown(&path), number + 1));
                        }
                    }
                }
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = BTreeMap::new();
    for folder in ["format", "runtime", "trainer", "tests", "examples"] {
        walk(&root.join(folder), &mut out);
    }
    out
}

/// One name per idea: a reader who meets a type's name knows which type it is.
#[test]
fn no_two_public_types_share_a_name() {
    let types = public_types();
    assert!(types.contains_key("Model") && types.contains_key("BlobMethod"), "the reader found no types");
    let shared: Vec<String> =
        types.iter().filter(|(_, at)| at.len() > 1).map(|(name, at)| format!("{name}: {}", at.join(", "))).collect();
    assert!(shared.is_empty(), "public types of one name:\n{}", shared.join("\n"));
}
