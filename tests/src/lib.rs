//! `shoal-tests` holds end-to-end tests that start the real `shoal` binary
//! (`target/<profile>/shoal`, built by the README's test command).
