//! DUET (GlocalTextPathNavCMT) in burn.
