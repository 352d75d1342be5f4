//! The traversal kernel in the SIMT model: the interpreter's frame under every lowering, deterministic
//! counters, and traffic of the kinds each lowering makes.

use lalo_passes::lower::{Approach, Spill};
use lalo_raytrace::builtin;
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, StackSize};

const W: u32 = 24;
const H: u32 = 18;

fn render(backend: Backend, lowering: Approach, stack: u32) -> pipeline::RenderOutcome {
    let scene = builtin::scene("small").unwrap().0;
    let cfg = RenderConfig {
        stack: StackSize::Fixed(stack),
        lowering: Some(lowering),
        ..RenderConfig::new("", backend, W, H)
    };
    pipeline::render_scene(&cfg, &scene, &mut |_| {})
        .unwrap_or_else(|e| panic!("{lowering} on {backend:?}: {e:#}"))
}

#[test]
fn every_lowering_renders_the_interpreters_frame_with_deterministic_counters() {
    for a in Approach::ALL {
        let want = render(Backend::Kernel(&lalo_targets::INTERP), a, 8);
        let got = render(Backend::Kernel(&lalo_targets::SIMT), a, 8);
        assert_eq!(got.ids, want.ids, "{a}");
        assert_eq!(got.rgba, want.rgba, "{a}");
        assert_eq!(got.overflow, want.overflow, "{a}");
        assert_eq!(got.report.hit_checksum, want.report.hit_checksum, "{a}");
        assert!(want.report.simt.is_none());
        let s = got.report.simt.clone().expect("a simt report");
        assert_eq!(
            Some(s.clone()),
            render(Backend::Kernel(&lalo_targets::SIMT), a, 8)
                .report
                .simt,
            "{a}: counters differ between two runs"
        );
        assert_eq!(s.warps, u64::from(W.div_ceil(8) * H.div_ceil(8) * 2));
        assert!(s.instructions_per_ray > 10.0, "{a}: {s:?}");
        assert!(s.efficiency > 0.0 && s.efficiency <= 1.0, "{a}: {s:?}");
        assert!(s.sectors_per_ray.nodes > 0.0 && s.sectors_per_ray.triangles > 0.0);
        // Each output word is written coalesced: a warp is 4 rows of 8 lanes, each row one aligned sector
        // (W is a multiple of 8, and lanes past the image's last row write nothing), so each of the
        // timed kernel's 4 outputs (id, t, rgba, overflow: the counters are the instrumented kernel's)
        // costs 1/8 sector per ray.
        let outputs = s.sectors_per_ray.outputs * 8.0;
        assert_eq!(outputs, 4.0, "{a}: {s:?}");
        let (scratch, local) = (s.sectors_per_ray.scratch, s.sectors_per_ray.local);
        match a {
            Approach::GlobalStack(_) => assert!(scratch > 0.0 && local == 0.0, "{a}: {s:?}"),
            Approach::VectorLocals => {
                assert!(
                    scratch == 0.0 && local > 0.0 && s.local_words == 8,
                    "{a}: {s:?}"
                )
            }
            Approach::ExpandTuples(_) => assert!(scratch == 0.0 && local == 0.0, "{a}: {s:?}"),
            // Workgroup memory moves no sectors; lanes of a warp at one depth touch consecutive words,
            // so no bank conflicts.
            Approach::WorkgroupStack => assert!(
                scratch == 0.0
                    && local == 0.0
                    && s.shared_instructions_per_ray > 0.0
                    && s.shared_wavefronts_per_ray == s.shared_instructions_per_ray,
                "{a}: {s:?}"
            ),
            // The window is registers; the vector behind it is filled once, so memory is always touched.
            Approach::Hybrid {
                spill: Spill::Local,
                ..
            } => assert!(
                scratch == 0.0 && local > 0.0 && s.local_words == 8,
                "{a}: {s:?}"
            ),
            Approach::Hybrid {
                spill: Spill::Global,
                ..
            } => assert!(scratch > 0.0 && local == 0.0, "{a}: {s:?}"),
        }
        assert!(s.registers > 0 && s.occupancy > 0.0 && s.occupancy <= 1.0);
        assert_eq!(s.modelled.len(), 2);
        assert!(s.modelled.iter().all(|m| m.ms > 0.0 && m.ms.is_finite()));
    }
}

#[test]
fn a_short_stack_in_registers_moves_no_local_memory() {
    // vec<u32, 4> is a register vector: dynamically indexed, but a select chain, not memory.
    let s = render(
        Backend::Kernel(&lalo_targets::SIMT),
        Approach::VectorLocals,
        4,
    )
    .report
    .simt
    .unwrap();
    assert_eq!(s.sectors_per_ray.local, 0.0);
    assert_eq!(s.local_words, 0);
}

/// The traversal kernel's sectors by cache level, under every lowering at N = 4, 14 and 64: present on both
/// profiles, the same in a second run, and what the L1s look up is exactly the loads and local stores the
/// uncached counters give (global stores bypass them).
#[test]
fn cache_levels_of_the_traversal_kernel_are_counted_and_deterministic() {
    for a in Approach::ALL {
        for n in [4, 14, 64] {
            let s = render(Backend::Kernel(&lalo_targets::SIMT), a, n)
                .report
                .simt
                .expect("a simt report");
            let again = render(Backend::Kernel(&lalo_targets::SIMT), a, n)
                .report
                .simt
                .expect("a simt report");
            assert_eq!(s, again, "{a} N={n}: counters differ between two runs");
            let sec = &s.sectors_per_ray;
            for m in &s.modelled {
                let c = m.cache.as_ref().unwrap_or_else(|| {
                    panic!(
                        "{a} N={n} {}: no cache model: {:?}",
                        m.profile, m.cache_note
                    )
                });
                let scratch = matches!(
                    a,
                    Approach::GlobalStack(_)
                        | Approach::Hybrid {
                            spill: Spill::Global,
                            ..
                        }
                );
                if !scratch {
                    let loads = sec.nodes + sec.triangles + sec.local;
                    assert!(
                        (c.l1_sectors_per_ray - loads).abs() < 1e-9,
                        "{a} N={n} {}: {c:?} against {sec:?}",
                        m.profile
                    );
                }
                assert!((0.0..=1.0).contains(&c.l1_hit_rate), "{c:?}");
                assert!((0.0..=1.0).contains(&c.l2_hit_rate), "{c:?}");
                // The BVH of builtin:small fits every L2: DRAM sees no more than the L2 looked up.
                assert!(c.dram_sectors_per_ray <= c.l2_sectors_per_ray, "{c:?}");
                assert!(
                    c.ms > 0.0 && c.ms.is_finite() && c.memory_ms <= c.ms,
                    "{c:?}"
                );
            }
        }
    }
}
