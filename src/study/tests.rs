use super::*;

/// E = 3 and E = 1 stored at range 4 (stored 0.75, 0.25) and at range 8 (0.375, 0.125).
fn output(range: f64, e: [f64; 2]) -> Output {
    Output {
        image: HostImage {
            width: 2,
            height: 1,
            data: e
                .iter()
                .map(|&e| [e / range, e / range, e / range, 1.0])
                .collect(),
        },
        scale: range,
        bias: 0.0,
    }
}

#[test]
fn outputs_compare_as_physical_values_across_encodings() {
    // The same E at two ranges is no error; one LSB of the reference's encoding (range 4:
    // 4/255 in E) in one colour channel of the other is exactly one LSB; alpha is not
    // rescaled (it would read as 255 LSB at half the scale otherwise).
    let reference = output(4.0, [3.0, 1.0]);
    let same = output(8.0, [3.0, 1.0]);
    let c = cmp(&same, &reference).unwrap();
    assert!(c.max_lsb < 1e-9, "{c:?}");
    let mut off = same.clone();
    off.image.data[1][2] += 4.0 / 255.0 / 8.0;
    let c = cmp(&off, &reference).unwrap();
    assert!((c.max_lsb - 1.0).abs() < 1e-9, "{c:?}");
    let biased = Output {
        bias: 0.5,
        image: HostImage {
            data: output(8.0, [2.5, 0.5]).image.data,
            ..same.image.clone()
        },
        ..same
    };
    assert!(cmp(&biased, &reference).unwrap().max_lsb < 1e-9);
}

fn row(w: u32, ms: f64, rms: f64) -> Row {
    Row {
        variant: "v".into(),
        width: w,
        height: w,
        profile: "p".into(),
        arithmetic: "integer".into(),
        median_ms: ms,
        runs: 1,
        max_lsb: rms,
        rms_lsb: rms,
        psnr_db: 0.0,
        effective_bits: 0.0,
        own_max_lsb: rms,
        own_rms_lsb: rms,
        pareto: false,
        clamped: ClampCounts::default(),
        clamped_stages: Vec::new(),
    }
}

#[test]
fn pareto_front_keeps_only_undominated_rows_per_size() {
    let mut rows = vec![
        row(8, 1.0, 4.0),  // fastest: on the front
        row(8, 2.0, 1.0),  // on the front
        row(8, 3.0, 2.0),  // dominated by (2, 1)
        row(8, 4.0, 0.0),  // most accurate: on the front
        row(16, 9.0, 9.0), // alone at its size: on the front
        row(8, 2.0, 1.0),  // a tie with row 1: neither dominates the other
        row(8, 1.03, 5.0), // slower than row 0 by 3 %, within the noise: stays
        row(8, 1.2, 4.5),  // 20 % slower than row 0 and less accurate: leaves
    ];
    mark_pareto(&mut rows);
    let front: Vec<bool> = rows.iter().map(|r| r.pareto).collect();
    assert_eq!(front, [true, true, false, true, true, true, true, false]);
    // The case that made the margin: gl10 measured 0.02 ms faster than gl8 and is more
    // accurate; gl8 (15.2 ms) must not leave the front for that.
    let mut rows = vec![row(128, 15.2, 1.37), row(128, 15.18, 0.374)];
    mark_pareto(&mut rows);
    assert!(rows[0].pareto && rows[1].pareto);
}

/// By-instruction units name each instruction by its index, line and statement: a
/// `disable` is "disable", and the iterations of a loop on one line are separate units.
#[test]
fn instruction_units_name_what_they_are() {
    let src = "image a = new 2 2\ntarget a\nenable blend\nfor k in 0..2 { clear k 0 0 0 }\ndisable blend\n";
    let prog = crate::lang::compile(src, std::path::Path::new("u.pipe"), &Default::default())
        .unwrap_or_else(|d| panic!("{d}"));
    let (of, names) = units(&prog, &Grouping::Instruction);
    assert_eq!(of.len(), prog.instrs.len());
    assert!(
        names.iter().any(|n| n.ends_with("line 3: enable")),
        "{names:?}"
    );
    assert!(
        names.iter().any(|n| n.ends_with("line 5: disable")),
        "{names:?}"
    );
    let clears = names.iter().filter(|n| n.contains("line 4:")).count();
    assert_eq!(clears, 2, "{names:?}");
}

/// A loss that halves per bit is rounding (no warning); one that stays, or barely falls,
/// across 8 bits is flagged; small losses and single profiles are not.
#[test]
fn error_that_does_not_fall_with_bits_is_flagged() {
    let with = |profile: &str, own: f64| {
        let mut r = row(8, 1.0, own);
        r.profile = profile.into();
        r.own_rms_lsb = own;
        r
    };
    let rounding = [with("gl8", 1.0), with("gl12", 0.06), with("gl16", 0.004)];
    assert!(bits_warnings(&rounding).is_empty());
    let clamped = [with("gl8", 73.0), with("gl12", 72.9), with("gl16", 72.9)];
    let w = bits_warnings(&clamped);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].contains("gl8 73.000") && w[0].contains("gl16 72.900"),
        "{w:?}"
    );
    assert!(w[0].contains("clamps no value"), "{w:?}");
    // With counts, the warning names the stage that clamped most and where.
    let mut counted = clamped.clone();
    let mut edges = ClampCounts::default();
    edges.0[0] = 96;
    let mut other = ClampCounts::default();
    other.0[7] = 3;
    counted[0].clamped_stages = vec![
        StageClamps {
            stage: "fill".into(),
            counts: other,
        },
        StageClamps {
            stage: "edges".into(),
            counts: edges,
        },
    ];
    counted[0].clamped = ClampCounts([96, 0, 0, 0, 0, 0, 0, 3]);
    let w = bits_warnings(&counted);
    assert!(
        w[0].contains("gl8 clamps 99 values") && w[0].contains("`edges`: 96 (transfer 96)"),
        "{w:?}"
    );
    assert!(bits_warnings(&[with("gl8", 0.4), with("gl16", 0.39)]).is_empty());
    assert!(bits_warnings(&[with("gl8", 73.0)]).is_empty());
    assert!(bits_warnings(&[with("gl8", 73.0), with("f32", 73.0)]).is_empty());
}

#[test]
fn median_of_odd_and_even_counts() {
    assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
    assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    assert!(median(&mut []).is_nan());
}

#[test]
fn variants_parse_and_bad_ones_say_why() {
    let v = Variant::parse("ctable=256+lut=129").unwrap();
    assert_eq!(v.overrides, ["ctable=256", "lut=129"]);
    for bad in ["", "ctable", "a=1+b"] {
        let e = Variant::parse(bad).unwrap_err();
        assert!(e.contains("NAME=VALUE"), "{bad}: {e}");
    }
}

#[test]
fn float_profiles_have_no_grid_to_attribute() {
    assert!(!has_grid(&Profile::ideal()));
    assert!(!has_grid(&Profile::preset("f32").unwrap()));
    assert!(has_grid(&Profile::preset("spec").unwrap()));
    assert!(has_grid(&Profile::gl8()));
}

#[test]
fn file_names_are_safe() {
    assert_eq!(file_safe("gl8 fused=1 64x64"), "gl8_fused_1_64x64");
    assert_eq!(file_safe("gl12,table=unorm8"), "gl12_table_unorm8");
}
