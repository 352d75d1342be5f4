//! Runs a kernel's printed PTX on the test-only PTX interpreter (`lalo-ptx-interp`, which reads the text only),
//! with the buffers and launch a CUDA runtime would give it: the uniform words (grid size, grid offset 0,
//! scratch base 0, the parameters), each input with its length, zeroed outputs and scratch, and blocks of the
//! shader backends' workgroup size over the grid.

#![allow(dead_code)]

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::layout::{workgroup_for, PARAMS_HEADER_WORDS};
use lalo_backends::ptx::{emit, ArrayStorage, PtxOptions};
use lalo_ir::{BoundsPolicy, Kernel};
use lalo_ptx_interp::{parse, run, Arg, Buffer, Launch, Memory, RunStats};

/// Instructions one thread may run: far above any test kernel's, so only a loop that never ends reaches it.
pub const THREAD_FUEL: u64 = 50_000_000;

/// A kernel printed to PTX and parsed back by the interpreter.
pub struct PtxKernel {
    /// The kernel it was printed from.
    pub kernel: Kernel,
    /// Whether the text is LLVM's (which may read stack bytes it never wrote; lalo's printer must not).
    llvm: bool,
    /// The printed text, for messages.
    pub text: String,
    module: lalo_ptx_interp::Module,
}

impl PtxKernel {
    /// Prints `k` under `bounds` and parses the text.
    pub fn new(k: &Kernel, bounds: BoundsPolicy) -> Result<PtxKernel, String> {
        PtxKernel::with_arrays(k, bounds, ArrayStorage::Local)
    }

    /// `k` printed as LLVM IR under `bounds`, compiled to PTX by LLVM's NVPTX backend (`opt-16`, `llc-16`), and
    /// parsed.
    pub fn from_llvm(k: &Kernel, bounds: BoundsPolicy) -> Result<PtxKernel, String> {
        let ll = lalo_backends::llvm::emit(k, bounds).map_err(|e| format!("LLVM printer: {e}"))?;
        let text = lalo_backends::llvm::to_ptx(&ll, 86).map_err(|e| format!("{e}\n{ll}"))?;
        let module = parse(&text)
            .map_err(|e| format!("PTX interpreter cannot read LLVM's PTX: {e}\n{text}"))?;
        Ok(PtxKernel {
            kernel: k.clone(),
            llvm: true,
            text,
            module,
        })
    }

    /// PTX `text` of `k`, parsed (lenient on local memory, as for LLVM's).
    pub fn from_text(k: &Kernel, text: String) -> PtxKernel {
        let module = parse(&text).unwrap_or_else(|e| panic!("{e}"));
        PtxKernel {
            kernel: k.clone(),
            llvm: true,
            text,
            module,
        }
    }

    /// Prints `k` under `bounds` with its array locals stored as `arrays` says, and parses the text.
    pub fn with_arrays(
        k: &Kernel,
        bounds: BoundsPolicy,
        arrays: ArrayStorage,
    ) -> Result<PtxKernel, String> {
        let opts = PtxOptions {
            bounds,
            sm: 86,
            arrays,
            line_info: false,
        };
        let text = emit(k, &opts).map_err(|e| format!("PTX printer: {e}"))?;
        let module = parse(&text)
            .map_err(|e| format!("PTX interpreter cannot read the printed text: {e}"))?;
        Ok(PtxKernel {
            kernel: k.clone(),
            llvm: false,
            text,
            module,
        })
    }

    /// Runs the kernel on `inputs`; the outputs, as the other backends return them.
    pub fn run(&self, inputs: &Inputs) -> Result<(Vec<BufferData>, RunStats), String> {
        let k = &self.kernel;
        let entry = self
            .module
            .entry(&k.name)
            .ok_or_else(|| format!("no entry `{}` in the printed module", k.name))?;
        let mut mem = Memory::default();
        let mut uniform = vec![inputs.grid.0, inputs.grid.1, 0, 0, 0];
        assert_eq!(uniform.len() as u32, PARAMS_HEADER_WORDS);
        uniform.extend(inputs.params.iter().map(|p| p.word()));
        let mut args = vec![Arg::Buffer(mem.add(Buffer::from_words("params", &uniform)))];
        for (i, b) in inputs.buffers.iter().enumerate() {
            let name = &k.inputs[i].name;
            args.push(Arg::Buffer(mem.add(Buffer::from_words(name, &b.words))));
            args.push(Arg::U32(b.words.len() as u32));
        }
        let invocations = inputs.invocations();
        let zeros = vec![0u32; invocations as usize];
        let outputs: Vec<usize> = k
            .outputs
            .iter()
            .map(|o| mem.add(Buffer::from_words(&o.name, &zeros)))
            .collect();
        args.extend(outputs.iter().map(|&b| Arg::Buffer(b)));
        // Workgroup-stack's scratch is the CTA's shared memory, not a parameter.
        if let Some(s) = k
            .scratch
            .filter(|s| s.layout != lalo_ir::ScratchLayout::Workgroup)
        {
            let words = vec![0u32; (s.bytes(invocations) / 4) as usize];
            args.push(Arg::Buffer(mem.add(Buffer::from_words("scratch", &words))));
        }
        let block = workgroup_for((0, 0, 0), k.grid.dims);
        let launch = Launch {
            grid: [
                inputs.grid.0.div_ceil(block.0).max(1),
                inputs.grid.1.div_ceil(block.1).max(1),
                1,
            ],
            block: [block.0, block.1, block.2],
            fuel: THREAD_FUEL,
            strict_local: !self.llvm,
        };
        let stats = run(entry, &launch, &args, &mut mem).map_err(|e| e.to_string())?;
        let data = outputs
            .iter()
            .zip(&k.outputs)
            .map(|(&b, o)| BufferData {
                elem: o.elem,
                words: mem.buffers[b].words(),
            })
            .collect();
        Ok((data, stats))
    }
}

/// Fails with the first differing element unless `got` and `want` hold the same bits, a NaN matching any NaN
/// (the PTX ISA does not define NaN payloads).
/// Whether `got` has `want`'s bits, NaN for NaN.
pub fn same_bits(got: &[BufferData], want: &[BufferData]) -> bool {
    let nan = |b: &BufferData, w: u32| b.elem == lalo_ir::Scalar::F32 && f32::from_bits(w).is_nan();
    got.len() == want.len()
        && got.iter().zip(want).all(|(g, w)| {
            g.words.len() == w.words.len()
                && g.words
                    .iter()
                    .zip(&w.words)
                    .all(|(&a, &b)| a == b || (nan(g, a) && nan(w, b)))
        })
}

pub fn assert_same_bits(
    what: &str,
    k: &Kernel,
    got: &[BufferData],
    want: &[BufferData],
    ptx: &str,
) {
    assert_eq!(got.len(), want.len(), "{what}: output count");
    let nan = |b: &BufferData, w: u32| b.elem == lalo_ir::Scalar::F32 && f32::from_bits(w).is_nan();
    for (o, (g, w)) in k.outputs.iter().zip(got.iter().zip(want)) {
        assert_eq!(
            g.words.len(),
            w.words.len(),
            "{what}: length of `{}`",
            o.name
        );
        let differs =
            |i: usize| g.words[i] != w.words[i] && !(nan(g, g.words[i]) && nan(w, w.words[i]));
        if let Some(i) = (0..g.words.len()).find(|&i| differs(i)) {
            panic!(
                "{what}: output `{}` element {i}: PTX 0x{:08x}, interpreter 0x{:08x}\n{ptx}",
                o.name, g.words[i], w.words[i]
            );
        }
    }
}
