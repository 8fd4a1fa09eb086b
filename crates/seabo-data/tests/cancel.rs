//! Cancellation: the process-wide flag (the binary's Ctrl-C) and the per-call probe (Python's
//! signal check) stop annotate cleanly, and neither leaks into the next run. One test alone in
//! this binary, since the flag is process-wide and other tests would see it.

use seabo_data::atomic::{check_cancel, request_cancel, reset_cancel, with_cancel_probe};
use seabo_data::{annotate, D4rlOptions, DataError, ExpertSelect, Format, Progress};

mod common;
use common::{annotate_options, entries, synthetic};

#[test]
fn interruptions_stop_annotate_cleanly_and_do_not_stick() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for fmt in [Format::Hdf5, Format::Arrow] {
        let id = format!("tt/src-{fmt}-v0");
        seabo_data::write_dataset(
            &synthetic(&id, &[30; 40], 3, 2, 1),
            root,
            &id,
            fmt,
            &seabo_data::WriteOptions::default(),
            &Progress::hidden(),
        )
        .unwrap();
    }
    let before = entries(&root.join("tt"));
    let opts = |src: &str, out: &str| {
        let mut o = annotate_options(root, src, None, out);
        o.expert.select = ExpertSelect::Best(2);
        o
    };
    for fmt in ["hdf5", "arrow"] {
        let src = format!("tt/src-{fmt}-v0");
        // a probe that says stop after k checks: every phase (read, rewards, write, commit) in turn
        let mut k = 0;
        loop {
            let mut n = 0;
            let r = with_cancel_probe(
                move |_| {
                    n += 1;
                    n > k
                },
                || annotate(&opts(&src, "tt/out-v0"), &Progress::hidden()),
            );
            match r {
                Err(DataError::Interrupted) => {
                    assert_eq!(
                        entries(&root.join("tt")),
                        before,
                        "{fmt}: nothing left after an interruption at check {k}"
                    );
                    k += 7;
                }
                Ok(_) => break,
                Err(e) => panic!("{fmt}: {e}"),
            }
        }
        assert!(k > 40, "{fmt}: the probe was consulted in every loop ({k} checks)");
        // and the run that got through is complete
        let out =
            seabo_data::load(root.join("tt/out-v0").to_str().unwrap(), &D4rlOptions::default(), &Progress::hidden())
                .unwrap();
        assert_eq!(out.episodes.len(), 40);
        std::fs::remove_dir_all(root.join("tt/out-v0")).unwrap();
    }
    // the process-wide flag (the binary's Ctrl-C handler) stops a run ...
    request_cancel();
    let e = annotate(&opts("tt/src-hdf5-v0", "tt/out-v0"), &Progress::hidden()).unwrap_err();
    assert!(matches!(e, DataError::Interrupted), "{e}");
    assert_eq!(entries(&root.join("tt")), before);
    // ... until the next run resets it
    reset_cancel();
    assert!(check_cancel().is_ok());
    annotate(&opts("tt/src-hdf5-v0", "tt/out-v0"), &Progress::hidden()).unwrap();
    assert!(root.join("tt/out-v0/data/main_data.hdf5").exists());
}
