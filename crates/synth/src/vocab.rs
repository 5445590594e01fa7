//! The fixed vocabulary of the synthetic world: room types, object types, instruction templates.

/// Room types (names may have two words; the policy and the tokenizer see the words).
pub const ROOM_TYPES: &[&str] = &[
    "kitchen",
    "bedroom",
    "bathroom",
    "living room",
    "dining room",
    "hallway",
    "office",
    "laundry room",
    "library",
    "gym",
    "nursery",
    "closet",
];

/// Index of "hallway" in [`ROOM_TYPES`] (used for corridors).
pub const HALLWAY: usize = 5;

/// Object types (one word each).
pub const OBJECTS: &[&str] = &[
    "sofa",
    "plant",
    "table",
    "bed",
    "door",
    "sink",
    "lamp",
    "chair",
    "fridge",
    "tv",
    "painting",
    "mirror",
    "shelf",
    "stove",
    "toilet",
    "bathtub",
    "desk",
    "armchair",
    "fireplace",
    "piano",
    "dresser",
    "counter",
    "bench",
    "clock",
    "vase",
    "cabinet",
    "washer",
    "computer",
    "crib",
    "treadmill",
    "bookcase",
    "rug",
    "box",
    "suitcase",
    "ladder",
    "bicycle",
];

/// Index of "door" in [`OBJECTS`] (placed at every door opening).
pub const DOOR: usize = 4;

/// Objects that obstruct a blocked edge in the inpainted views.
pub const OBSTACLES: &[&str] = &[
    "chair", "box", "plant", "table", "suitcase", "ladder", "bicycle",
];

/// Object pool per room type (same order as [`ROOM_TYPES`]) and typical object heights (m).
pub fn room_pool(room: usize) -> &'static [&'static str] {
    match room {
        0 => &[
            "fridge", "stove", "sink", "counter", "table", "cabinet", "clock",
        ],
        1 => &["bed", "lamp", "dresser", "painting", "mirror", "rug"],
        2 => &["sink", "toilet", "bathtub", "mirror", "cabinet"],
        3 => &[
            "sofa",
            "tv",
            "armchair",
            "fireplace",
            "plant",
            "painting",
            "lamp",
            "piano",
        ],
        4 => &["table", "chair", "vase", "painting", "cabinet", "clock"],
        5 => &["painting", "plant", "bench", "clock", "vase"],
        6 => &["desk", "chair", "shelf", "computer", "lamp", "bookcase"],
        7 => &["washer", "sink", "shelf", "cabinet", "box"],
        8 => &["bookcase", "armchair", "lamp", "desk", "rug", "clock"],
        9 => &["treadmill", "bench", "mirror", "tv", "plant"],
        10 => &["crib", "dresser", "lamp", "rug", "armchair"],
        _ => &["shelf", "box", "suitcase", "mirror", "ladder"],
    }
}

/// Height of an object's centre above the floor (m).
pub fn object_height(object: &str) -> f64 {
    match object {
        "painting" | "mirror" | "clock" => 1.6,
        "lamp" | "shelf" | "bookcase" | "fridge" | "door" => 1.1,
        "tv" | "cabinet" | "computer" | "dresser" | "ladder" => 1.0,
        "counter" | "sink" | "stove" | "desk" | "piano" | "treadmill" | "vase" => 0.9,
        "rug" => 0.05,
        _ => 0.5,
    }
}

/// Index of an object name in [`OBJECTS`].
pub fn object_index(name: &str) -> Option<usize> {
    OBJECTS.iter().position(|o| *o == name)
}

/// Exit phrases for the start room (`{R}` = room name).
pub const EXIT: &[&str] = &["walk out of the {R}", "exit the {R}", "leave the {R}"];

/// Moves towards an object landmark, by turn (straight, left, right, around); `{X}` = object.
pub const MOVE_OBJECT: &[&[&str]] = &[
    &[
        "walk past the {X}",
        "go straight to the {X}",
        "continue past the {X}",
        "head towards the {X}",
    ],
    &[
        "turn left at the {X}",
        "go left towards the {X}",
        "turn left and walk to the {X}",
    ],
    &[
        "turn right at the {X}",
        "go right towards the {X}",
        "turn right and walk to the {X}",
    ],
    &["turn around and walk to the {X}", "go back towards the {X}"],
];

/// Moves into a room landmark, by turn; `{R}` = room name.
pub const MOVE_ROOM: &[&[&str]] = &[
    &[
        "enter the {R}",
        "go into the {R}",
        "walk straight into the {R}",
    ],
    &["turn left into the {R}", "go left into the {R}"],
    &["turn right into the {R}", "go right into the {R}"],
    &["turn around and go into the {R}", "go back into the {R}"],
];

/// First move (no turn word); `{X}` object or `{R}` room.
pub const FIRST_OBJECT: &[&str] = &["walk towards the {X}", "go to the {X}", "head to the {X}"];
pub const FIRST_ROOM: &[&str] = &["go into the {R}", "walk into the {R}", "head into the {R}"];

/// Joiners between clauses.
pub const JOIN: &[&str] = &[", ", ", then ", " and "];

/// Stop phrases (`{X}` = object near the goal).
pub const STOP: &[&str] = &[
    "stop by the {X}",
    "wait next to the {X}",
    "stop near the {X}",
    "stop at the {X}",
];

/// Words that introduce the start room (its mention is not a move).
pub const EXIT_WORDS: &[&str] = &["of", "exit", "leave"];

/// Words that introduce the goal object (its mention is not a move).
pub const STOP_WORDS: &[&str] = &["stop", "wait"];

/// Special tokens of the synthetic WordPiece vocabulary, in id order.
pub const SPECIAL_TOKENS: &[&str] = &["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"];

/// Splits text into lower-case words and punctuation, as BERT's basic tokenizer does for ASCII.
pub fn words(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for c in text.chars() {
        if c.is_alphanumeric() {
            cur.extend(c.to_lowercase());
        } else {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            if c.is_ascii_punctuation() {
                out.push(c.to_string());
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The tokenizer vocabulary: special tokens, then every word the generator can emit, sorted.
pub fn vocabulary() -> Vec<String> {
    let mut set = std::collections::BTreeSet::new();
    let mut add = |s: &str| {
        for w in words(&s.replace("{X}", " ").replace("{R}", " ")) {
            set.insert(w);
        }
    };
    for s in EXIT
        .iter()
        .chain(FIRST_OBJECT)
        .chain(FIRST_ROOM)
        .chain(JOIN)
        .chain(STOP)
    {
        add(s);
    }
    for group in MOVE_OBJECT.iter().chain(MOVE_ROOM) {
        for s in group.iter() {
            add(s);
        }
    }
    for s in ROOM_TYPES.iter().chain(OBJECTS) {
        add(s);
    }
    add(". ,");
    let mut v: Vec<String> = SPECIAL_TOKENS.iter().map(|s| s.to_string()).collect();
    v.extend(set);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_and_obstacles_are_known_objects() {
        for r in 0..ROOM_TYPES.len() {
            for o in room_pool(r) {
                assert!(object_index(o).is_some(), "{o}");
            }
        }
        for o in OBSTACLES {
            assert!(object_index(o).is_some(), "{o}");
        }
        assert_eq!(OBJECTS[DOOR], "door");
        assert_eq!(ROOM_TYPES[HALLWAY], "hallway");
    }

    #[test]
    fn words_split_like_bert_basic() {
        assert_eq!(
            words("Walk out of the Kitchen, then stop."),
            [
                "walk", "out", "of", "the", "kitchen", ",", "then", "stop", "."
            ]
        );
    }

    #[test]
    fn vocabulary_is_unique_and_starts_with_specials() {
        let v = vocabulary();
        assert_eq!(&v[..5], SPECIAL_TOKENS);
        let set: std::collections::BTreeSet<_> = v.iter().collect();
        assert_eq!(set.len(), v.len());
        for w in ["living", "room", "sofa", "towards", ".", ","] {
            assert!(v.iter().any(|x| x == w), "{w}");
        }
    }
}
