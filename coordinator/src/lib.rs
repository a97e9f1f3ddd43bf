//! gprl coordinator library (filled by the evolution issue).
