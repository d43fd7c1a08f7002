//! Config errors name the file, the section and the key.

use perch_common::PipelineFile;
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct Limits {
    dec: f64,
    acc: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct Section {
    law: String,
    bang_bang: Limits,
}

fn load(text: &str) -> String {
    let f = PipelineFile::parse("lab.toml".into(), text).expect("valid TOML");
    f.section::<Section>("guidance")
        .map(|_| String::new())
        .unwrap_or_else(|e| e.to_string())
}

#[test]
fn a_wrong_type_names_the_key() {
    let e =
        load("[guidance]\nlaw = \"bang-bang\"\n[guidance.bang_bang]\ndec = \"fast\"\nacc = 0.1\n");
    assert!(
        e.contains("lab.toml") && e.contains("[guidance]") && e.contains("bang_bang.dec"),
        "{e}"
    );
    assert!(e.contains("invalid type"), "{e}");
}

#[test]
fn an_unknown_key_names_the_key() {
    let e = load("[guidance]\nlaw = \"bang-bang\"\ncolour = 1\n[guidance.bang_bang]\ndec = -2.5\nacc = 0.1\n");
    assert!(e.contains("lab.toml") && e.contains("colour"), "{e}");
}

#[test]
fn a_missing_key_and_a_missing_section_are_named() {
    let e = load("[guidance]\nlaw = \"bang-bang\"\n");
    assert!(e.contains("bang_bang"), "{e}");
    let e = load("[safety]\ncone_m = 1\n");
    assert!(e.contains("[guidance] is missing"), "{e}");
    assert!(
        load("[guidance]\nlaw = \"x\"\n[guidance.bang_bang]\ndec = -2.5\nacc = 0.1\n").is_empty()
    );
}
