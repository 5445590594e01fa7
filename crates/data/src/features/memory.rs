//! In-memory feature store (tests, small synthetic worlds).

use std::collections::HashMap;
use std::sync::Arc;

use super::{
    FeatureError, FeatureStore, InpaintStore, NUM_VIEWS, ViewFeatures, inpaint_key, view_key,
};

/// Features held in a `HashMap` by key (`view_key` / `inpaint_key` strings).
#[derive(Debug, Clone, Default)]
pub struct MemoryFeatureStore {
    dim: usize,
    items: HashMap<String, ViewFeatures>,
}

impl MemoryFeatureStore {
    pub fn new(dim: usize) -> Self {
        MemoryFeatureStore {
            dim,
            items: HashMap::new(),
        }
    }

    /// Inserts (or replaces) `key`; `views` must hold 36 × dim floats.
    pub fn insert(&mut self, key: impl Into<String>, views: Vec<f32>) -> Result<(), FeatureError> {
        let key = key.into();
        if views.len() != NUM_VIEWS * self.dim {
            return Err(FeatureError::BadShape {
                file: "<memory>".into(),
                key,
                found: vec![views.len()],
                expected: vec![NUM_VIEWS * self.dim],
            });
        }
        self.items.insert(key, Arc::from(views));
        Ok(())
    }

    pub fn insert_views(
        &mut self,
        scan: &str,
        viewpoint: &str,
        views: Vec<f32>,
    ) -> Result<(), FeatureError> {
        self.insert(view_key(scan, viewpoint), views)
    }

    pub fn insert_inpainted(
        &mut self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
        views: Vec<f32>,
    ) -> Result<(), FeatureError> {
        self.insert(inpaint_key(scan, path_id, here, other), views)
    }

    pub fn get(&self, key: &str) -> Option<ViewFeatures> {
        self.items.get(key).cloned()
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Keys, sorted.
    pub fn keys(&self) -> Vec<&str> {
        let mut k: Vec<&str> = self.items.keys().map(String::as_str).collect();
        k.sort_unstable();
        k
    }
}

impl FeatureStore for MemoryFeatureStore {
    fn dim(&self) -> usize {
        self.dim
    }

    fn views(&self, scan: &str, viewpoint: &str) -> Result<ViewFeatures, FeatureError> {
        let key = view_key(scan, viewpoint);
        self.items
            .get(&key)
            .cloned()
            .ok_or(FeatureError::MissingKey {
                file: "<memory>".into(),
                key,
            })
    }
}

impl InpaintStore for MemoryFeatureStore {
    fn dim(&self) -> usize {
        self.dim
    }

    fn inpainted(
        &self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
    ) -> Result<Option<ViewFeatures>, FeatureError> {
        Ok(self
            .items
            .get(&inpaint_key(scan, path_id, here, other))
            .cloned())
    }
}
