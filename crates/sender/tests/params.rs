//! `--params` is a JSON object of [`sender::Params`] fields: a misspelt or
//! removed key must stop the run, not silently track with the defaults.

use sender::Params;

#[test]
fn an_unknown_key_is_an_error_that_names_it() {
    let e = serde_json::from_str::<Params>(r#"{"prior": 0.05, "bogus": 1}"#).unwrap_err().to_string();
    assert!(e.contains("unknown field `bogus`"), "{e}");
    // Settings that were removed are unknown now too.
    for gone in ["mouth_model", "mask_interior", "lid_profile", "affine", "motion", "open_step"] {
        let e = serde_json::from_str::<Params>(&format!(r#"{{"{gone}": 0}}"#)).unwrap_err().to_string();
        assert!(e.contains(&format!("unknown field `{gone}`")), "{gone}: {e}");
    }
}

#[test]
fn known_keys_override_and_the_rest_keep_their_defaults() {
    let p: Params = serde_json::from_str(r#"{"prior": 0.05, "bank": 2}"#).unwrap();
    let d = Params::default();
    assert_eq!((p.prior, p.bank), (0.05, 2));
    assert_eq!((p.radius, p.depth, p.lower_wide), (d.radius, d.depth, d.lower_wide));
    let e: Params = serde_json::from_str("{}").unwrap();
    assert_eq!(format!("{e:?}"), format!("{d:?}"));
}
