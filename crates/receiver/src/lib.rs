//! Salam receiver: the deformable 2-D triangle face model (mouth, eyes,
//! eyebrows, outline; the jaw follows the lower lip), animated from FCPs and
//! rendered on the CPU, as a cartoon or texture-mapped from a keyframe.
