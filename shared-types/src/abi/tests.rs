use super::*;

#[test]
fn every_field_is_its_c_type_times_its_dimensions() {
    let structs = structs();
    for s in &structs {
        let mut end = 0;
        for f in &s.fields {
            let elem = c_type_size(f.c_type, &structs)
                .unwrap_or_else(|| panic!("{}.{}: unknown C type {}", s.name, f.name, f.c_type));
            let n: usize = f
                .dims
                .iter()
                .map(|d| dim_value(d).unwrap_or_else(|| panic!("unknown dimension {d}")))
                .product();
            assert_eq!(elem * n, f.size, "{}.{}", s.name, f.name);
            assert!(
                f.offset >= end,
                "{}.{} overlaps its predecessor",
                s.name,
                f.name
            );
            end = f.offset + f.size;
        }
        assert!(end <= s.size, "{}", s.name);
    }
}

#[test]
fn payload_types_carry_the_layout_version() {
    let suffix = format!(".v{LAYOUT_VERSION}");
    let payloads: Vec<_> = structs().into_iter().filter_map(|s| s.type_name).collect();
    assert_eq!(payloads.len(), 4);
    assert!(
        payloads
            .iter()
            .all(|t| t.starts_with("hatn.") && t.ends_with(&suffix))
    );
}

#[test]
fn macro_case_splits_words() {
    assert_eq!(macro_case("PredictionFrame"), "PREDICTION_FRAME");
}
