//! VLN evaluation metrics: TL, NE, SR, OSR, SPL, nDTW, SDTW, CLS.
