//! Replays gymnasium traces against the native environments (filled by the environments work).
