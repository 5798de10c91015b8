//! Every input the fuzzers kept (`fuzz/corpus/<target>/`) and every crash
//! they found (`fuzz/regressions/<target>/`), replayed through the same
//! harness on stable: a regression of a fixed crash fails CI.

use std::path::Path;

#[test]
fn every_kept_input_and_every_past_crash_is_handled() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut replayed = 0;
    for (name, run) in tilt3d_fuzz_harness::TARGETS {
        for kind in ["corpus", "regressions"] {
            let dir = root.join(kind).join(name);
            let Ok(entries) = std::fs::read_dir(&dir) else { continue };
            let mut files: Vec<_> = entries.filter_map(Result::ok).map(|e| e.path()).collect();
            files.sort();
            for f in files {
                let data = std::fs::read(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                // A panic here names the file through the test's output.
                eprintln!("{name}: {}", f.display());
                run(&data);
                replayed += 1;
            }
        }
    }
    assert!(replayed >= tilt3d_fuzz_harness::TARGETS.len(), "the corpora are in the repository ({replayed} inputs)");
}
