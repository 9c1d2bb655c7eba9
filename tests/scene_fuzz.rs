//! Fuzzing the scene loader: mutations of every shipped scene, random text, and well-formed
//! scenes with hostile values go to `Scene::from_toml_str`. It must never panic, an error must
//! say what is wrong, and a scene it accepts must be within the documented ranges and survive
//! the TOML round trip unchanged.
//!
//! The seed is fixed (`SCENE_FUZZ_SEED` changes it) and the run is capped in time
//! (`SCENE_FUZZ_SECONDS`, default 20) as well as in cases (`SCENE_FUZZ_CASES`, default 2000), so
//! CI time is bounded on any machine.

use fixedpipe::scene::Scene;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: env_or("SCENE_FUZZ_CASES", 2000),
        rng_seed: RngSeed::Fixed(env_or("SCENE_FUZZ_SEED", 0x5CE4E)),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// True once the time cap has passed: later cases return at once.
fn out_of_time() -> bool {
    static START: OnceLock<Instant> = OnceLock::new();
    let start = *START.get_or_init(Instant::now);
    start.elapsed() > Duration::from_secs(env_or("SCENE_FUZZ_SECONDS", 20))
}

fn scenes() -> &'static Vec<String> {
    static TEXTS: OnceLock<Vec<String>> = OnceLock::new();
    TEXTS.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("programs/scenes");
        let mut v = Vec::new();
        for dir in [root.clone(), root.join("hard")] {
            for e in std::fs::read_dir(dir).unwrap().flatten() {
                if e.path().extension().is_some_and(|x| x == "toml") {
                    v.push(std::fs::read_to_string(e.path()).unwrap());
                }
            }
        }
        v.sort();
        v
    })
}

/// The loader's contract on one text.
fn check(text: &str) {
    match Scene::from_toml_str(text) {
        Err(e) => assert!(!e.to_string().trim().is_empty()),
        Ok(s) => {
            assert!(s.grid.size >= 1, "{s:?}");
            assert!(s.grid.extent.is_finite() && s.grid.extent > 0.0, "{s:?}");
            assert!(s.water.depth.is_finite() && s.water.depth > 0.0, "{s:?}");
            assert!(s.grid.size <= 4096, "{s:?}");
            assert!(
                s.water.ior.is_finite() && s.water.ior > 1.0 && s.water.ior <= 3.0,
                "{s:?}"
            );
            assert!(
                s.light.elevation > 0.0 && s.light.elevation <= 90.0,
                "{s:?}"
            );
            for w in &s.water.waves {
                assert!(w.amplitude.is_finite(), "{s:?}");
            }
            let again = Scene::from_toml_str(&s.to_toml_string())
                .unwrap_or_else(|e| panic!("a loaded scene does not reload: {e}\n{s:?}"));
            assert_eq!(again, s);
        }
    }
}

#[derive(Clone, Debug)]
enum Mutation {
    Delete(prop::sample::Index),
    Insert(prop::sample::Index, char),
    DeleteLine(prop::sample::Index),
    DuplicateLine(prop::sample::Index),
    /// Replaces the value of a `key = value` line.
    Value(prop::sample::Index, &'static str),
}

const HOSTILE: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "18446744073709551616",
    "4294967296",
    "65536",
    "100000",
    "\"text\"",
    "[]",
    "[[[[1]]]]",
    "{}",
    "true",
    "0.0000001",
    "90.0000001",
    "1.0",
    "2",
    "1979-05-27",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    let chars = prop::sample::select(vec!['=', '[', ']', '"', '\n', '.', '-', '9', 'e', '#', ' ']);
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Mutation::Delete),
        (any::<prop::sample::Index>(), chars).prop_map(|(i, c)| Mutation::Insert(i, c)),
        any::<prop::sample::Index>().prop_map(Mutation::DeleteLine),
        any::<prop::sample::Index>().prop_map(Mutation::DuplicateLine),
        (any::<prop::sample::Index>(), prop::sample::select(HOSTILE))
            .prop_map(|(i, v)| Mutation::Value(i, v)),
    ]
}

fn apply(text: &str, muts: &[Mutation]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for m in muts {
        if lines.is_empty() {
            break;
        }
        match m {
            Mutation::Delete(i) | Mutation::Insert(i, _) => {
                let l = i.index(lines.len());
                let mut chars: Vec<char> = lines[l].chars().collect();
                let k = i.index(chars.len() + 1);
                match m {
                    Mutation::Delete(_) if k < chars.len() => {
                        chars.remove(k);
                    }
                    Mutation::Insert(_, c) => chars.insert(k, *c),
                    _ => {}
                }
                lines[l] = chars.into_iter().collect();
            }
            Mutation::DeleteLine(i) => {
                lines.remove(i.index(lines.len()));
            }
            Mutation::DuplicateLine(i) => {
                let l = i.index(lines.len());
                lines.insert(l, lines[l].clone());
            }
            Mutation::Value(i, v) => {
                let keyed: Vec<usize> = (0..lines.len())
                    .filter(|&k| lines[k].contains(" = "))
                    .collect();
                if let Some(&l) = keyed.get(i.index(keyed.len().max(1))) {
                    let key = lines[l].split(" = ").next().unwrap().to_string();
                    lines[l] = format!("{key} = {v}");
                }
            }
        }
    }
    lines.join("\n")
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn mutated_scenes(file in any::<prop::sample::Index>(), muts in prop::collection::vec(mutation(), 1..6)) {
        if out_of_time() { return Ok(()); }
        let texts = scenes();
        check(&apply(&texts[file.index(texts.len())], &muts));
    }

    #[test]
    fn random_text(text in "[ -~\n]{0,600}") {
        if out_of_time() { return Ok(()); }
        check(&text);
    }

    #[test]
    fn hostile_values_in_every_field(
        size in prop::sample::select(HOSTILE),
        depth in prop::sample::select(HOSTILE),
        elevation in prop::sample::select(HOSTILE),
        amplitude in prop::sample::select(HOSTILE),
        m in prop::sample::select(HOSTILE),
        fps in prop::sample::select(HOSTILE),
    ) {
        if out_of_time() { return Ok(()); }
        check(&format!(
            "[grid]\nsize = {size}\n[water]\ndepth = {depth}\n[[water.waves]]\namplitude = {amplitude}\nm = {m}\nn = 1\nphase = 0\n\
             [light]\nelevation = {elevation}\n[time]\nfps = {fps}\n"
        ));
    }
}

#[test]
fn every_shipped_scene_passes_the_contract() {
    assert!(scenes().len() >= 15, "only {} scenes", scenes().len());
    for t in scenes() {
        check(t);
        assert!(Scene::from_toml_str(t).is_ok());
    }
}
