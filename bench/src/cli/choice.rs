//! Flags whose value is one of a fixed list: clap [`ValueEnum`]s, the lists taken from where the libraries
//! define them, and one message for a value that is not in the list.

use clap::builder::{PossibleValue, TypedValueParser};
use clap::error::ErrorKind;
use clap::ValueEnum;
use lalo_ir::BoundsPolicy;
use lalo_passes::lower::{Approach, LOWERINGS};
use lalo_raytrace::kernel::Traversal;
use lalo_raytrace::pipeline::Backend;
use std::ffi::OsStr;
use std::marker::PhantomData;
use std::sync::LazyLock;

/// `a, b or c`: the names of `T`'s values.
pub fn or_list<T: ValueEnum>() -> String {
    let names: Vec<String> = T::value_variants()
        .iter()
        .filter_map(|v| v.to_possible_value())
        .map(|p| p.get_name().to_string())
        .collect();
    match names.as_slice() {
        [init @ .., last] if !init.is_empty() => format!("{} or {last}", init.join(", ")),
        _ => names.concat(),
    }
}

/// The error for `value`, which is not one of `T`'s: "unknown WHAT `VALUE`: a, b or c".
pub fn unknown<T: ValueEnum>(what: &str, value: &str) -> String {
    format!("unknown {what} `{value}`: {}", or_list::<T>())
}

/// Parses a flag into `T`, reporting an unknown value as [`unknown`] does.
#[derive(Clone)]
pub struct Choice<T> {
    what: &'static str,
    _value: PhantomData<fn() -> T>,
}

impl<T> Choice<T> {
    /// A parser whose error calls the value a `what`, e.g. "bounds policy".
    pub fn new(what: &'static str) -> Choice<T> {
        Choice {
            what,
            _value: PhantomData,
        }
    }
}

impl<T: ValueEnum + Clone + Send + Sync + 'static> TypedValueParser for Choice<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<T, clap::Error> {
        let text = value.to_string_lossy();
        T::from_str(&text, false).map_err(|_| {
            clap::Error::raw(
                ErrorKind::InvalidValue,
                format!("{}\n", unknown::<T>(self.what, &text)),
            )
            .with_cmd(cmd)
        })
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            T::value_variants()
                .iter()
                .filter_map(ValueEnum::to_possible_value),
        ))
    }
}

/// A [`ValueEnum`] wrapping a library type whose values and names the library lists.
macro_rules! named_arg {
    ($(#[$doc:meta])* $arg:ident($inner:ty), $all:expr, $name:expr) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub struct $arg(pub $inner);

        impl ValueEnum for $arg {
            fn value_variants<'a>() -> &'a [Self] {
                static ALL: LazyLock<Vec<$arg>> =
                    LazyLock::new(|| $all.into_iter().map($arg).collect());
                &ALL
            }

            fn to_possible_value(&self) -> Option<PossibleValue> {
                let name: fn($inner) -> &'static str = $name;
                Some(PossibleValue::new(name(self.0)))
            }
        }
    };
}

named_arg!(
    /// `--approach`: an approach of `lower-locals`, as the lowering registry lists them.
    ApproachArg(&'static str),
    Approach::APPROACHES.iter().copied(),
    |a| a
);
named_arg!(
    /// `--variant`: a variant or layout of some approach, as the lowering registry lists them.
    VariantArg(&'static str),
    variants(),
    |v| v
);
named_arg!(
    /// `--bounds`: a bounds policy.
    BoundsArg(BoundsPolicy),
    BoundsPolicy::ALL,
    BoundsPolicy::name
);
named_arg!(
    /// `lalo run --backend`: a target, as the target list names them.
    TargetArg(&'static str),
    lalo_targets::names(),
    |t| t
);
named_arg!(
    /// `lalo render --backend`: where a render runs.
    RenderBackendArg(Backend),
    crate::render::render_backends(),
    Backend::name
);
named_arg!(
    /// `--traversal`: how the kernel walks the BVH.
    TraversalArg(Traversal),
    Traversal::ALL,
    Traversal::name
);

/// Every approach's variants, in registry order, each name once.
fn variants() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for v in LOWERINGS.iter().filter_map(|l| l.choice.map(|(_, v)| v)) {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// `--builder`: the BVH builder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BuilderArg {
    /// Median split on the longest axis.
    Median,
    /// The surface area heuristic.
    Sah,
}

impl BuilderArg {
    /// The name on the command line, `median` or `sah`.
    pub fn name(self) -> &'static str {
        match self {
            BuilderArg::Median => "median",
            BuilderArg::Sah => "sah",
        }
    }
}
