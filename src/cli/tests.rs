use super::*;

#[test]
fn set_values_parse_through_the_language() {
    assert_eq!(
        lang::parse_override("size=128").unwrap(),
        ("size".into(), ParamValue::Num(128.0))
    );
    let (_, v) = lang::parse_override("waves=[[0.1, 1, 2, 0], [0.2, 3, 4, 5]]").unwrap();
    assert!(matches!(v, ParamValue::List(ref l) if l.len() == 2));
    for bad in ["size", "size=abc", "size=[1,2", "a-b=1"] {
        assert!(lang::parse_override(bad).is_err(), "{bad}");
    }
}
