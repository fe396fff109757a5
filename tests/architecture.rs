//! Rules of ARCHITECTURE.md checked on the sources (a text scan, milliseconds): only
//! `gazemap-formats` and `gazemap-vision`'s frame readers (`input`, `image`) touch the file
//! system among the library crates, and every JSON schema the code writes or reads
//! (`"gazemap.NAME/N"`) is documented in docs/formats.md.

use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// The text of a source file before its unit tests (`#[cfg(test)]` followed by `mod`).
fn code_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let end = (0..lines.len())
        .find(|&i| {
            lines[i].trim() == "#[cfg(test)]"
                && lines
                    .get(i + 1)
                    .is_some_and(|l| l.trim_start().starts_with("mod "))
        })
        .unwrap_or(lines.len());
    lines[..end].join("\n")
}

#[test]
fn only_formats_and_the_frame_readers_touch_the_file_system() {
    let allowed = [
        "crates/gazemap-formats/",
        "crates/gazemap-vision/src/input.rs",
        "crates/gazemap-vision/src/image.rs",
    ];
    let calls = [
        "std::fs::",
        "fs::read",
        "fs::write",
        "File::open",
        "File::create",
        "OpenOptions",
        "image::open",
    ];
    let mut found = Vec::new();
    for file in rust_files(&root().join("crates")) {
        let rel = file
            .strip_prefix(root())
            .unwrap()
            .to_string_lossy()
            .into_owned();
        if !rel.contains("/src/") || allowed.iter().any(|a| rel.starts_with(a)) {
            continue;
        }
        for (k, line) in code_of(&file).lines().enumerate() {
            if line.trim_start().starts_with("//") {
                continue;
            }
            if let Some(call) = calls.iter().find(|c| line.contains(*c)) {
                found.push(format!("{rel}:{}: {call}", k + 1));
            }
        }
    }
    assert!(
        found.is_empty(),
        "file-system access outside gazemap-formats and vision's frame readers (ARCHITECTURE.md):\n{}",
        found.join("\n")
    );
}

#[test]
fn every_schema_in_the_code_is_documented_in_formats_md() {
    let docs = std::fs::read_to_string(root().join("docs/formats.md")).unwrap();
    let mut files = rust_files(&root().join("src"));
    files.extend(rust_files(&root().join("crates")).into_iter().filter(|f| {
        f.strip_prefix(root())
            .unwrap()
            .to_string_lossy()
            .contains("/src/")
    }));
    let mut missing = Vec::new();
    let mut seen = 0;
    for file in files {
        let code = code_of(&file);
        let mut rest = code.as_str();
        while let Some(at) = rest.find("\"gazemap.") {
            let tail = &rest[at + 1..];
            let end = tail.find('"').unwrap_or(tail.len());
            let schema = &tail[..end];
            // A schema name: gazemap.NAME/N.
            if schema.contains('/')
                && schema
                    .rsplit('/')
                    .next()
                    .is_some_and(|v| !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()))
            {
                seen += 1;
                if !docs.contains(schema) {
                    missing.push(format!("{}: {schema}", file.display()));
                }
            }
            rest = &tail[end..];
        }
    }
    assert!(seen >= 10, "the scan found only {seen} schema names");
    assert!(
        missing.is_empty(),
        "schemas without a section in docs/formats.md:\n{}",
        missing.join("\n")
    );
}
