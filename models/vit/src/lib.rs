//! The ViT-B/16 image encoder of the R2R-UNO features: timm 0.4.8's `vit_base_patch16_224`
//! (<https://github.com/rwightman/pytorch-image-models/blob/v0.4.8/timm/models/vision_transformer.py>,
//! `VisionTransformer`, `Block`, `Attention`, `Mlp`, `PatchEmbed`), run by
//! `VLN-DUET/preprocess/compute_feature.py` of honghd16/ObstructedVLN @93a593c. `forward_features`
//! returns token 0 after the final LayerNorm (timm 0.4.8; modern timm returns all tokens).
//! Module paths are timm's, so a timm state dict (safetensors or `.pth`) loads by key name.

mod model;

pub use model::{Attention, Block, Mlp, PatchEmbed, VisionTransformer, VitConfig};
