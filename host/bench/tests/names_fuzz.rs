//! Fuzz of the campaign parser's names and the paths made from them (issue
//! 23): hostile names (control characters, separators, dots, quotes,
//! non-ASCII, over-long) as the campaign's, a controller's and a variant's
//! name. `parse` never panics; what it accepts has no control character
//! and stays within the length limit; every folder and file name made from
//! an accepted name is one safe component inside the folder it is meant
//! for (no separator, no leading dot, never empty, length-limited).
//! Deterministic (a fixed seed, 3,000 cases), so it runs in CI like any test.

use std::path::{Component, Path, PathBuf};

use sledge_judge::campaign::{Campaign, MAX_NAME_CHARS};
use sledge_record::{file_component, run_file_name, MAX_COMPONENT_CHARS};

/// xorshift64*: no dependency, same cases everywhere.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Pieces attackers and careless users put in names.
const PIECES: &[&str] = &[
    "/",
    "\\",
    ".",
    "..",
    "../",
    "/tmp/victim",
    "~",
    "\0",
    "\u{1b}[2J",
    "\n",
    "\r",
    "\t",
    "\u{7f}",
    "\u{85}",
    "\u{202e}",
    "\u{feff}",
    "é",
    "名",
    "😀",
    "\"",
    "'",
    " ",
    "-",
    "_",
    "a",
    "Z",
    "9",
    "con",
    ".git",
    "*",
    "?",
    "$HOME",
    "%s",
    "{}",
    "[",
    "]",
    "=",
];

fn name(rng: &mut Rng) -> String {
    let mut s = String::new();
    let parts = match rng.below(20) {
        0 => 0,
        1 => 200 + rng.below(200), // over the limits
        _ => 1 + rng.below(8),
    };
    for _ in 0..parts {
        s += PIECES[rng.below(PIECES.len())];
    }
    s
}

fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// `child` is exactly one normal component inside `dir`.
fn one_component_in(dir: &Path, child: &Path) {
    assert_eq!(
        child.parent(),
        Some(dir),
        "{child:?} not directly in {dir:?}"
    );
    let last = child.components().next_back();
    assert!(
        matches!(last, Some(Component::Normal(_))),
        "{child:?}: {last:?}"
    );
}

/// A safe file or folder name of at most `max_bytes`.
fn check_component(c: &str, from: &str, max_bytes: usize) {
    assert!(!c.is_empty(), "{from:?}: empty");
    assert!(!c.starts_with('.'), "{from:?} -> {c:?}");
    assert!(
        !c.contains(['/', '\\', '\0']) && !c.chars().any(char::is_control),
        "{from:?} -> {c:?}"
    );
    assert!(c.len() <= max_bytes, "{from:?} -> {c:?}");
}

#[test]
fn hostile_names_never_panic_nor_become_paths() {
    let mut rng = Rng(0x5eed_0023);
    let (mut accepted, mut refused) = (0, 0);
    let out = PathBuf::from("/work/out");
    for _ in 0..3000 {
        let (campaign, controller, variant) = (name(&mut rng), name(&mut rng), name(&mut rng));
        let text = format!(
            "name = {}\nsequences = [\"fast-travel\"]\n[[controller]]\nname = {}\npreset = \"pi\"\n\
             [[variant]]\nname = {}\nm_total = 1.1\n",
            toml_str(&campaign),
            toml_str(&controller),
            toml_str(&variant)
        );
        let Ok(c) = Campaign::parse(&text, "fuzz.toml") else {
            refused += 1;
            continue;
        };
        accepted += 1;
        for n in [&c.name, &c.controllers[0].name, &c.variants[0].name] {
            assert!(!n.chars().any(char::is_control), "accepted {n:?}");
            assert!(n.chars().count() <= MAX_NAME_CHARS, "accepted {n:?}");
        }
        // The sweep's default folder, the recordings' file names (ext4
        // takes 255 bytes).
        let folder = file_component(&c.name);
        check_component(&folder, &c.name, MAX_COMPONENT_CHARS);
        let sweeps = Path::new("sledge-sweeps");
        one_component_in(sweeps, &sweeps.join(&folder));
        for p in c.plans() {
            let f = run_file_name(&out, &p.run_name, 1_766_000_000_000_000_000);
            one_component_in(&out, &f);
            let file = f.file_name().unwrap().to_string_lossy().into_owned();
            check_component(&file, &p.run_name, 255);
        }
    }
    // Both sides exercised.
    assert!(
        accepted > 100 && refused > 100,
        "{accepted} accepted, {refused} refused"
    );
}
