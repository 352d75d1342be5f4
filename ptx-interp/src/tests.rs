//! The manual's semantics on small hand-written modules; expected values are worked out here by hand.

use super::*;

/// A module whose one thread runs `body` (which leaves its result in `%r1`) and stores `%r1` to `out[0]`.
fn module(body: &str) -> String {
    format!(
        ".version 8.0\n.target sm_86\n.address_size 64\n\
         .visible .entry k(\n\t.param .u64 p_out\n)\n{{\n\
         \t.reg .b32 %r<8>;\n\t.reg .b64 %rd<4>;\n\t.reg .pred %p<4>;\n\t.local .align 4 .b32 arr[4];\n\
         {body}\n\tld.param.u64 %rd1, [p_out];\n\tcvta.to.global.u64 %rd1, %rd1;\n\
         \tst.global.b32 [%rd1], %r1;\n\tret;\n}}\n"
    )
}

fn try_eval(body: &str) -> Result<u32, String> {
    let m = parse(&module(body)).map_err(|e| e.to_string())?;
    let mut mem = Memory::default();
    let out = mem.add(Buffer::from_words("out", &[0]));
    let launch = Launch {
        grid: [1, 1, 1],
        block: [1, 1, 1],
        fuel: 10_000,
        strict_local: true,
    };
    run(&m.entries[0], &launch, &[Arg::Buffer(out)], &mut mem).map_err(|e| e.to_string())?;
    Ok(mem.buffers[out].words()[0])
}

fn eval(body: &str) -> u32 {
    try_eval(body).unwrap_or_else(|e| panic!("{e}\n{body}"))
}

fn f32_of(body: &str) -> f32 {
    f32::from_bits(eval(body))
}

#[test]
fn shifts_clamp_the_amount_to_the_width() {
    assert_eq!(eval("mov.b32 %r2, 1;\nshl.b32 %r1, %r2, 33;"), 0);
    assert_eq!(eval("mov.b32 %r2, 1;\nshl.b32 %r1, %r2, 31;"), 0x8000_0000);
    assert_eq!(eval("mov.b32 %r2, 0x80000000;\nshr.u32 %r1, %r2, 32;"), 0);
    // An arithmetic shift by the width or more fills with the sign.
    assert_eq!(eval("mov.b32 %r2, -8;\nshr.s32 %r1, %r2, 40;"), u32::MAX);
    assert_eq!(
        eval("mov.b32 %r2, -8;\nshr.s32 %r1, %r2, 1;"),
        (-4i32) as u32
    );
    assert_eq!(eval("mov.b32 %r2, -8;\nshr.b32 %r1, %r2, 1;"), 0x7fff_fffc);
}

#[test]
fn float_comparisons_are_ordered_unless_suffixed_u() {
    let nan = "mov.b32 %r2, 0f7FC00000;\nmov.b32 %r3, 0f3F800000;\n";
    let cmp = |c: &str| {
        eval(&format!(
            "{nan}setp.{c}.f32 %p1, %r2, %r3;\nselp.u32 %r1, 1, 0, %p1;"
        ))
    };
    assert_eq!(cmp("ne"), 0);
    assert_eq!(cmp("neu"), 1);
    assert_eq!(cmp("lt"), 0);
    assert_eq!(cmp("geu"), 1);
    assert_eq!(cmp("nan"), 1);
    assert_eq!(cmp("num"), 0);
    // -0 == +0.
    let zeros = "mov.b32 %r2, 0f80000000;\nmov.b32 %r3, 0f00000000;\nsetp.eq.f32 %p1, %r2, %r3;\n";
    assert_eq!(eval(&format!("{zeros}selp.u32 %r1, 1, 0, %p1;")), 1);
}

#[test]
fn integer_comparisons_follow_the_type_signedness() {
    let cmp = |t: &str| {
        eval(&format!(
            "mov.b32 %r2, -1;\nsetp.lt.{t} %p1, %r2, 1;\nselp.u32 %r1, 1, 0, %p1;"
        ))
    };
    assert_eq!(cmp("s32"), 1);
    assert_eq!(cmp("u32"), 0);
    assert!(
        try_eval("mov.b32 %r2, 1;\nsetp.lt.b32 %p1, %r2, 1;\nselp.u32 %r1, 1, 0, %p1;").is_err()
    );
}

#[test]
fn float_to_integer_conversions_saturate_and_send_nan_to_zero() {
    let cvt = |to: &str, x: &str| eval(&format!("mov.b32 %r2, {x};\ncvt.rzi.{to}.f32 %r1, %r2;"));
    assert_eq!(cvt("s32", "0f4F32D05E"), i32::MAX as u32); // 3e9
    assert_eq!(cvt("s32", "0fCF32D05E"), i32::MIN as u32); // -3e9
    assert_eq!(cvt("s32", "0f7FC00000"), 0);
    assert_eq!(cvt("s32", "0fBFC00000"), (-1i32) as u32); // -1.5 toward zero
    assert_eq!(cvt("u32", "0fBF800000"), 0); // -1
    assert_eq!(cvt("u32", "0f7F800000"), u32::MAX); // +inf
                                                    // Integral roundings of a float keep the sign of zero and NaN.
    let floor = |x: &str| f32_of(&format!("mov.b32 %r2, {x};\ncvt.rmi.f32.f32 %r1, %r2;"));
    assert_eq!(floor("0fBF000000"), -1.0);
    assert_eq!(floor("0f80000000").to_bits(), 0x8000_0000);
    assert!(floor("0f7FC00000").is_nan());
    let nearest = f32_of("mov.b32 %r2, 0f40200000;\ncvt.rni.f32.f32 %r1, %r2;"); // 2.5
    assert_eq!(nearest, 2.0);
    // Integer to float rounds to nearest even: 2^24 + 1 is not representable.
    assert_eq!(
        f32_of("mov.b32 %r2, 16777217;\ncvt.rn.f32.u32 %r1, %r2;"),
        16_777_216.0
    );
    assert_eq!(f32_of("mov.b32 %r2, -3;\ncvt.rn.f32.s32 %r1, %r2;"), -3.0);
    assert!(
        try_eval("mov.b32 %r2, 1;\ncvt.f32.u32 %r1, %r2;").is_err(),
        "int to float needs a rounding"
    );
}

#[test]
fn rounded_float_operations_are_ieee_and_keep_subnormals() {
    // The smallest normal halved is a subnormal, not zero (no .ftz).
    let half =
        f32_of("mov.b32 %r2, 0f00800000;\nmov.b32 %r3, 0f40000000;\ndiv.rn.f32 %r1, %r2, %r3;");
    assert_eq!(half.to_bits(), 0x0040_0000);
    assert_eq!(
        f32_of("mov.b32 %r2, 0f40000000;\nsqrt.rn.f32 %r1, %r2;"),
        2f32.sqrt()
    );
    // fma rounds once: (1 + 2^-12)^2 - 1 keeps the 2^-24 term that mul.rn then add.rn lose.
    let a = "mov.b32 %r2, 0f3F800800;\nmov.b32 %r3, 0fBF800000;\n";
    let fused = f32_of(&format!("{a}fma.rn.f32 %r1, %r2, %r2, %r3;"));
    let split = f32_of(&format!(
        "{a}mul.rn.f32 %r4, %r2, %r2;\nadd.rn.f32 %r1, %r4, %r3;"
    ));
    let x = f32::from_bits(0x3F80_0800);
    assert_eq!(fused, x.mul_add(x, -1.0));
    assert_eq!(split, x * x - 1.0);
    assert_ne!(fused, split);
    assert_eq!(
        eval("mov.b32 %r2, 0f3F800000;\nneg.f32 %r1, %r2;"),
        0xBF80_0000
    );
}

#[test]
fn float_min_and_max_return_the_number_beside_a_nan_and_order_the_zeros() {
    let op = |o: &str, a: &str, b: &str| {
        eval(&format!(
            "mov.b32 %r2, {a};\nmov.b32 %r3, {b};\n{o}.f32 %r1, %r2, %r3;"
        ))
    };
    let (nan, one, two) = ("0f7FC00000", "0f3F800000", "0f40000000");
    assert_eq!(op("min", nan, one), 0x3F80_0000);
    assert_eq!(op("max", one, nan), 0x3F80_0000);
    assert_eq!(op("min", nan, nan), 0x7fff_ffff);
    assert_eq!(op("min", one, two), 0x3F80_0000);
    assert_eq!(op("max", one, two), 0x4000_0000);
    assert_eq!(op("min", "0f00000000", "0f80000000"), 0x8000_0000);
    assert_eq!(op("max", "0f80000000", "0f00000000"), 0);
    assert_eq!(op("max.NaN", one, nan), 0x7fff_ffff);
    assert_eq!(op("min.NaN", one, two), 0x3F80_0000);
}

#[test]
fn unrounded_float_arithmetic_is_refused() {
    let e = try_eval("mov.b32 %r2, 0f3F800000;\nadd.f32 %r1, %r2, %r2;").unwrap_err();
    assert!(e.contains("contracted into an fma"), "{e}");
    assert!(e.starts_with("13:1:"), "{e}");
}

#[test]
fn integer_arithmetic_wraps_and_widens() {
    assert_eq!(eval("mov.b32 %r2, 0xffffffff;\nadd.u32 %r1, %r2, 2;"), 1);
    assert_eq!(eval("mov.b32 %r2, 0x10000;\nmul.lo.u32 %r1, %r2, %r2;"), 0);
    assert_eq!(eval("mov.b32 %r2, 0x10000;\nmul.hi.u32 %r1, %r2, %r2;"), 1);
    assert_eq!(eval("mov.b32 %r2, -2;\nmul.hi.s32 %r1, %r2, 3;"), u32::MAX);
    let wide = "mov.b32 %r2, -2;\nmul.wide.s32 %rd2, %r2, 3;\ncvt.u32.u64 %r1, %rd2;\n";
    assert_eq!(eval(wide), (-6i32) as u32);
    let high = "mov.b32 %r2, -2;\nmul.wide.u32 %rd2, %r2, 3;\nshr.u64 %rd2, %rd2, 32;\ncvt.u32.u64 %r1, %rd2;";
    assert_eq!(eval(high), 2); // (2^32 - 2) * 3 = 2 * 2^32 + ...
    assert_eq!(eval("mov.b32 %r2, 7;\nmad.lo.u32 %r1, %r2, %r2, 1;"), 50);
    assert_eq!(
        eval("mov.b32 %r2, -7;\ndiv.s32 %r1, %r2, 2;"),
        (-3i32) as u32
    );
    assert_eq!(
        eval("mov.b32 %r2, -7;\nrem.s32 %r1, %r2, 2;"),
        (-1i32) as u32
    );
    assert_eq!(
        eval("mov.b32 %r2, -7;\ndiv.u32 %r1, %r2, 2;"),
        (u32::MAX - 6) / 2
    );
    assert_eq!(
        eval("mov.b32 %r2, -7;\nmin.s32 %r1, %r2, 2;"),
        (-7i32) as u32
    );
    assert_eq!(eval("mov.b32 %r2, -7;\nmin.u32 %r1, %r2, 2;"), 2);
    assert_eq!(eval("mov.b32 %r2, 5;\nneg.s32 %r1, %r2;"), (-5i32) as u32);
    assert_eq!(eval("mov.b32 %r2, 5;\nnot.b32 %r1, %r2;"), !5);
    assert_eq!(eval("mov.b32 %r2, -5;\nabs.s32 %r1, %r2;"), 5);
    // 16-bit registers: truncation, sign extension, 16-bit wrapping.
    let b16 = ".reg .b16 %rs<3>;\nmov.b32 %r2, 0x1ffff;\ncvt.u16.u32 %rs1, %r2;\nadd.s16 %rs2, %rs1, 2;\n";
    assert_eq!(eval(&format!("{b16}cvt.u32.u16 %r1, %rs2;")), 1);
    assert_eq!(eval(&format!("{b16}cvt.s32.s16 %r1, %rs1;")), u32::MAX);
    assert_eq!(
        f32_of("mov.b32 %r2, 0f40000000;\nrcp.rn.f32 %r1, %r2;"),
        0.5
    );
    // The most negative integer is its own absolute value.
    assert_eq!(
        eval("mov.b32 %r2, 0x80000000;\nabs.s32 %r1, %r2;"),
        0x8000_0000
    );
}

#[test]
fn undefined_results_are_errors() {
    let zero = try_eval("mov.b32 %r2, 1;\nmov.b32 %r3, 0;\ndiv.u32 %r1, %r2, %r3;").unwrap_err();
    assert!(zero.contains("divides by zero"), "{zero}");
    let overflow = try_eval("mov.b32 %r2, 0x80000000;\ndiv.s32 %r1, %r2, -1;").unwrap_err();
    assert!(overflow.contains("most negative"), "{overflow}");
    let unwritten = try_eval("add.u32 %r1, %r5, 1;").unwrap_err();
    assert!(
        unwritten.contains("reads `%r5` before anything wrote it"),
        "{unwritten}"
    );
    let local = try_eval("mov.u64 %rd2, arr;\nld.local.b32 %r1, [%rd2+4];").unwrap_err();
    assert!(local.contains("reads local byte 4 before"), "{local}");
}

#[test]
fn local_arrays_are_bounded_and_addressed_by_symbol() {
    let body = "mov.b32 %r2, 2;\nmov.u64 %rd2, arr;\nmul.wide.u32 %rd3, %r2, 4;\nadd.s64 %rd2, %rd2, %rd3;\n\
                st.local.b32 [%rd2], 42;\nld.local.b32 %r1, [arr+8];";
    assert_eq!(eval(body), 42);
    let past =
        try_eval("mov.b32 %r2, 7;\nst.local.b32 [arr+16], %r2;\nmov.b32 %r1, 0;").unwrap_err();
    assert!(past.contains("outside every `.local` array"), "{past}");
    // Generic addressing of a local array through cvta.local.
    let generic =
        "mov.u64 %rd2, arr;\ncvta.local.u64 %rd2, %rd2;\nmov.b32 %r2, 9;\nst.b32 [%rd2+12], %r2;\n\
                   ld.local.b32 %r1, [arr+12];";
    assert_eq!(eval(generic), 9);
}

#[test]
fn global_accesses_are_bounded() {
    let e = try_eval("mov.b32 %r1, 1;\nld.param.u64 %rd2, [p_out];\nst.global.b32 [%rd2+4], %r1;")
        .unwrap_err();
    assert!(
        e.contains("byte 4 of buffer `out`, which has 4 bytes"),
        "{e}"
    );
    let mis =
        try_eval("mov.b32 %r1, 1;\nld.param.u64 %rd2, [p_out];\nst.global.b32 [%rd2+2], %r1;")
            .unwrap_err();
    assert!(mis.contains("aligned"), "{mis}");
}

#[test]
fn guarded_branches_loop_and_fuel_stops_a_loop_that_never_ends() {
    // Sums 1..=10.
    let body =
        "mov.b32 %r1, 0;\nmov.b32 %r2, 1;\n$L_1:\nsetp.gt.u32 %p1, %r2, 10;\n@%p1 bra $L_2;\n\
                add.u32 %r1, %r1, %r2;\nadd.u32 %r2, %r2, 1;\nbra $L_1;\n$L_2:";
    assert_eq!(eval(body), 55);
    let forever = try_eval("mov.b32 %r1, 0;\n$L_1:\n@!%p0 bra $L_1;").unwrap_err();
    assert!(forever.contains("before anything wrote it"), "{forever}");
    let spin =
        try_eval("mov.b32 %r1, 0;\nsetp.eq.u32 %p1, %r1, 0;\n$L_1:\n@%p1 bra $L_1;").unwrap_err();
    assert!(spin.contains("fuel"), "{spin}");
}

#[test]
fn every_thread_runs_with_its_own_ids() {
    let src = ".version 8.0\n.target sm_90\n.address_size 64\n.visible .entry k(.param .u64 p_out, .param .u32 n)\n{\n\
               .reg .b32 %r<8>;\n.reg .b64 %rd<4>;\n.reg .pred %p<2>;\n\
               mov.u32 %r1, %ctaid.x;\nmov.u32 %r2, %ntid.x;\nmov.u32 %r3, %tid.x;\nmad.lo.u32 %r4, %r1, %r2, %r3;\n\
               ld.param.u32 %r5, [n];\nsetp.ge.u32 %p1, %r4, %r5;\n@%p1 ret;\n\
               ld.param.u64 %rd1, [p_out];\ncvta.to.global.u64 %rd1, %rd1;\nmul.wide.u32 %rd2, %r4, 4;\n\
               add.s64 %rd3, %rd1, %rd2;\nmul.lo.u32 %r6, %r4, %r4;\nst.global.u32 [%rd3], %r6;\nret;\n}\n";
    let m = parse(src).unwrap();
    let mut mem = Memory::default();
    let out = mem.add(Buffer::from_words("out", &[7; 10]));
    let launch = Launch {
        grid: [3, 1, 1],
        block: [4, 1, 1],
        fuel: 100,
        strict_local: true,
    };
    let stats = run(
        &m.entries[0],
        &launch,
        &[Arg::Buffer(out), Arg::U32(10)],
        &mut mem,
    )
    .unwrap();
    assert_eq!(
        mem.buffers[out].words(),
        (0..10).map(|i| i * i).collect::<Vec<u32>>()
    );
    assert_eq!(stats.threads, 12);
    let wrong = run(
        &m.entries[0],
        &launch,
        &[Arg::Buffer(out), Arg::U64(10)],
        &mut mem,
    )
    .unwrap_err();
    assert!(wrong.to_string().contains("parameter `n`"), "{wrong}");
}

#[test]
fn text_outside_the_subset_is_refused_with_its_place() {
    let e = parse(&module("\tatom.global.add.u32 %r1, [%rd1], 1;")).unwrap_err();
    assert!(e.message.contains("outside the PTX subset"), "{e}");
    assert_eq!((e.line, e.col), (12, 2));
    let e = parse(&module("mov.b64 %r1, %rd1;")).unwrap_err();
    assert!(e.message.contains("W32, the instruction needs W64"), "{e}");
    let e = parse(&module("bra $nowhere;")).unwrap_err();
    assert!(e.message.contains("unknown name `$nowhere`"), "{e}");
    let e = parse(&module(".const .b32 s[4];")).unwrap_err();
    assert!(e.message.contains("outside"), "{e}");
}

#[test]
fn bit_field_extract_zero_or_sign_extends_the_field() {
    let bfe = |t: &str, a: &str, pos: u32, len: u32| {
        eval(&format!(
            "mov.b32 %r2, {a};\nbfe.{t} %r1, %r2, {pos}, {len};"
        ))
    };
    // 0xF0 from bit 4, 4 bits: 0xF; signed, the field's top bit (1) fills the rest.
    assert_eq!(bfe("u32", "0xF0", 4, 4), 0xF);
    assert_eq!(bfe("s32", "0xF0", 4, 4), u32::MAX);
    assert_eq!(bfe("s32", "0x70", 4, 4), 0x7);
    // A zero length gives zero, whatever the type.
    assert_eq!(bfe("s32", "-1", 3, 0), 0);
    // A field past the msb stops there: its sign is bit 31.
    assert_eq!(bfe("u32", "0x80000000", 28, 8), 0x8);
    assert_eq!(bfe("s32", "0x80000000", 28, 8), 0xFFFF_FFF8);
    // Only the low 8 bits of the position and length count.
    assert_eq!(bfe("u32", "0xF0", 0x104, 0x204), 0xF);
}

/// `.shared` arrays are the CTA's: a thread reads back what it stored, and an address past them is an
/// error that names the shared memory.
#[test]
fn shared_arrays_hold_what_a_thread_stores() {
    let body = ".shared .align 4 .b32 s[8];\n\tmov.u64 %rd2, s;\n\tmov.b32 %r2, 41;\n\
                st.shared.b32 [%rd2+12], %r2;\n\tld.shared.b32 %r3, [%rd2+12];\n\tadd.u32 %r1, %r3, 1;";
    assert_eq!(eval(body), 42);
    let past = ".shared .align 4 .b32 s[8];\n\tmov.u64 %rd2, s;\n\tld.shared.b32 %r1, [%rd2+32];";
    let e = try_eval(past).unwrap_err();
    assert!(e.contains("outside the CTA's 32 bytes"), "{e}");
}

#[test]
fn byte_loads_extend_into_a_16_bit_register_and_byte_stores_write_one_byte() {
    // out[0] = 0x80ff7f01: byte 1 is 0x7f, byte 2 is 0xff (-1 signed), byte 3 is 0x80 (-128 signed).
    let body = ".reg .b16 %rs<4>;\nmov.b32 %r2, 0x80ff7f01;\nld.param.u64 %rd2, [p_out];\n\
                cvta.to.global.u64 %rd2, %rd2;\nst.global.b32 [%rd2], %r2;\n\
                ld.global.u8 %rs1, [%rd2+1];\nld.global.s8 %rs2, [%rd2+2];\nld.global.s8 %rs3, [%rd2+3];\n\
                cvt.u32.u16 %r3, %rs1;\ncvt.s32.s16 %r4, %rs2;\ncvt.s32.s16 %r5, %rs3;\n\
                add.s32 %r3, %r3, %r4;\nmul.lo.s32 %r5, %r5, 256;\nadd.s32 %r1, %r3, %r5;";
    assert_eq!(eval(body) as i32, 0x7f - 1 - 128 * 256);
    // A byte store replaces byte 0 and leaves the rest of the word.
    let body = ".reg .b16 %rs<2>;\nmov.b32 %r2, 0x80ff7f01;\nld.param.u64 %rd2, [p_out];\n\
                cvta.to.global.u64 %rd2, %rd2;\nst.global.b32 [%rd2], %r2;\nmov.b16 %rs1, 0x1234;\n\
                st.global.u8 [%rd2], %rs1;\nld.global.b32 %r1, [%rd2];";
    assert_eq!(eval(body), 0x80ff_7f34);
}
