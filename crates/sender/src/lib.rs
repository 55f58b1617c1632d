//! Salam sender: frame input and the FCP tracker.
//!
//! Frames come from an image folder, a `.y4m` file or y4m on stdin; the
//! tracker follows the 29 FCPs with normalized cross-correlation optical flow
//! (the seed paper's 11×11 template over a 21×21 search window, and better).
