//! Every `ValueEnum` choice is named as the libraries parse it (a unit test of `src/choices.rs`).

use super::*;

#[test]
fn every_choice_is_named_as_the_libraries_parse_it() {
    for c in PresetChoice::value_variants() {
        assert!(nestdex_act::Preset::named(&name(c)).is_ok(), "{c:?}");
    }
    for c in ArmActionsChoice::value_variants() {
        assert!(nestdex_act::ArmActions::named(&name(c)).is_ok(), "{c:?}");
    }
    for c in StateFeaturesChoice::value_variants() {
        assert!(nestdex_act::StateFeatures::named(&name(c)).is_ok(), "{c:?}");
    }
    for c in DtypeChoice::value_variants() {
        assert!(nestdex_vision::parse_dtype(&name(c)).is_ok(), "{c:?}");
    }
    for c in PlatformChoice::value_variants() {
        let p = nestdex_paper::platforms::check_platform(&name(c));
        assert!(p.is_ok(), "{c:?}");
    }
    assert_eq!(name(&StateFeaturesChoice::NoArmEffort), "no-arm-effort");
    assert_eq!(name(&EnsembleChoice::Temporal), "temporal");
    assert_eq!(name(&HandChoice::Operator), "operator");
    assert_eq!(name(&SkillChoice::Pinch), "pinch");
}
