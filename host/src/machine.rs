//! Where a measurement came from, as results files record it: the CPU (the
//! model name Linux reports, the core generation where family, model and
//! stepping tell it, as virtual machines often report only "AMD EPYC" or
//! "Intel Xeon CPU @ 2.00GHz", and the vector extensions dpx's kernels use)
//! and the command that ran.

use dpx_cpu::Features;

/// A one-line name of this machine's CPU, e.g. `AMD EPYC (Zen 3, family 25
/// model 1): AVX2`.
pub fn cpu() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    describe(&info, Features::detect())
}

/// The environment variables that choose which kernels compute (the edge's
/// `DPX_KERNEL`, the training kernels' `DPX_MLP_KERNEL`): a command run with
/// one set computes on another path, so its line names it.
const KERNEL_KNOBS: [&str; 2] = ["DPX_KERNEL", "DPX_MLP_KERNEL"];

/// This process's command line, the program by its file name and paths
/// inside the working directory relative to it, after the kernel knobs set
/// ([`KERNEL_KNOBS`]): what a results file records as the command that made
/// it, the same on every machine.
pub fn command() -> String {
    let mut args = std::env::args();
    let program = args.next().unwrap_or_default();
    let program = std::path::Path::new(&program)
        .file_name()
        .map_or(program.clone(), |f| f.to_string_lossy().into_owned());
    let cwd = std::env::current_dir().unwrap_or_default();
    let args: Vec<String> = args.collect();
    let line = relative_to(&cwd.to_string_lossy(), program, &args);
    with_knobs(|k| std::env::var(k).ok(), line)
}

/// `line` after `NAME=value` for each kernel knob `var` says is set.
fn with_knobs(var: impl Fn(&str) -> Option<String>, line: String) -> String {
    KERNEL_KNOBS
        .iter()
        .filter_map(|k| var(k).map(|v| format!("{k}={v} ")))
        .chain(std::iter::once(line))
        .collect()
}

/// `program args...` with every `cwd/` inside an argument taken out.
fn relative_to(cwd: &str, program: String, args: &[String]) -> String {
    let prefix = format!("{}/", cwd.trim_end_matches('/'));
    let keep = cwd.is_empty() || prefix == "/";
    std::iter::once(program)
        .chain(args.iter().map(|a| {
            if keep {
                a.clone()
            } else {
                a.replace(&prefix, "")
            }
        }))
        .collect::<Vec<_>>()
        .join(" ")
}

/// [`cpu`] from the text of `/proc/cpuinfo` and the detected features.
fn describe(cpuinfo: &str, f: Features) -> String {
    let field = |key: &str| {
        cpuinfo.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    let name = field("model name").unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let number = |key| field(key).and_then(|v| v.parse::<u32>().ok());
    let core = match (
        field("vendor_id").as_deref(),
        number("cpu family"),
        number("model"),
    ) {
        (Some("AuthenticAMD"), Some(family), Some(model)) => {
            let generation = match (family, model) {
                (23, 0..=0x2f) => Some("Zen 1"),
                (23, _) => Some("Zen 2"),
                (25, 0..=0x0f | 0x20..=0x5f) => Some("Zen 3"),
                (25, _) => Some("Zen 4"),
                (26, _) => Some("Zen 5"),
                _ => None,
            };
            let fm = format!("family {family} model {model}");
            Some(generation.map_or(fm.clone(), |g| format!("{g}, {fm}")))
        }
        (Some("GenuineIntel"), Some(6), Some(model)) => {
            let stepping = number("stepping");
            // Intel's Xeon cores by model and stepping (model 85 is three
            // generations).
            let generation = match (model, stepping) {
                (85, Some(0..=4)) => Some("Skylake-SP"),
                (85, Some(5..=7)) => Some("Cascade Lake"),
                (85, Some(_)) => Some("Cooper Lake"),
                (106 | 108, _) => Some("Ice Lake-SP"),
                (143, _) => Some("Sapphire Rapids"),
                (207, _) => Some("Emerald Rapids"),
                (173, _) => Some("Granite Rapids"),
                _ => None,
            };
            let fms = match stepping {
                Some(s) => format!("family 6 model {model} stepping {s}"),
                None => format!("family 6 model {model}"),
            };
            Some(generation.map_or(fms.clone(), |g| format!("{g}, {fms}")))
        }
        _ => None,
    };
    let mut isa: Vec<&str> = Vec::new();
    if f.avx2_fma {
        isa.push("AVX2");
    }
    if f.avx_vnni {
        isa.push("AVX-VNNI");
    }
    if f.avx512 {
        isa.push("AVX-512");
    }
    if f.avx512_vnni {
        isa.push("VNNI");
    }
    if f.avx512_bf16 {
        isa.push("BF16");
    }
    if f.amx_int8 || f.amx_bf16 {
        isa.push("AMX");
    }
    if f.neon {
        isa.push("NEON");
    }
    if f.dotprod {
        isa.push("dotprod");
    }
    if f.i8mm {
        isa.push("i8mm");
    }
    let isa = if isa.is_empty() {
        "portable paths only".to_string()
    } else {
        isa.join(", ")
    };
    match core {
        Some(core) => format!("{name} ({core}): {isa}"),
        None => format!("{name}: {isa}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kernel_knob_set_is_written_before_the_command() {
        let none = |_: &str| None;
        assert_eq!(with_knobs(none, "dpx-edge bench".into()), "dpx-edge bench");
        let kernel = |k: &str| (k == "DPX_KERNEL").then(|| "avx2".to_string());
        assert_eq!(
            with_knobs(kernel, "dpx-edge bench".into()),
            "DPX_KERNEL=avx2 dpx-edge bench"
        );
    }

    #[test]
    fn paths_inside_the_working_directory_are_written_relative_to_it() {
        let args = [
            "--python",
            "/home/u/dpx/.venv/bin/python3",
            "--out=/home/u/dpx/runs/a",
            "/home/u/dpxx/b",
            "/tmp/c",
        ]
        .map(String::from);
        assert_eq!(
            relative_to("/home/u/dpx", "dpx".into(), &args),
            "dpx --python .venv/bin/python3 --out=runs/a /home/u/dpxx/b /tmp/c"
        );
        assert_eq!(relative_to("/", "dpx".into(), &args[4..]), "dpx /tmp/c");
    }

    #[test]
    fn an_amd_epyc_is_named_by_its_generation() {
        let info =
            "vendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\n";
        let f = Features {
            avx2_fma: true,
            ..Features::NONE
        };
        assert_eq!(
            describe(info, f),
            "AMD EPYC (Zen 3, family 25 model 1): AVX2"
        );
        let zen1 = info.replace("25", "23");
        assert_eq!(
            describe(&zen1, f),
            "AMD EPYC (Zen 1, family 23 model 1): AVX2"
        );
    }

    #[test]
    fn an_intel_xeon_is_named_by_its_generation() {
        let info = "vendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 85\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.00GHz\nstepping\t: 4\n";
        let f = Features {
            avx2_fma: true,
            avx512: true,
            ..Features::NONE
        };
        assert_eq!(
            describe(info, f),
            "Intel(R) Xeon(R) CPU @ 2.00GHz (Skylake-SP, family 6 model 85 stepping 4): AVX2, AVX-512"
        );
        let cascade = info.replace("stepping\t: 4", "stepping\t: 7");
        assert!(describe(&cascade, f).contains("(Cascade Lake, family 6 model 85 stepping 7)"));
        let sapphire = "vendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 143\nmodel name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz\n";
        let amx = Features {
            avx2_fma: true,
            avx512: true,
            avx512_vnni: true,
            avx512_bf16: true,
            amx_int8: true,
            amx_bf16: true,
            ..Features::NONE
        };
        assert_eq!(
            describe(sapphire, amx),
            "Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz (Sapphire Rapids, family 6 model 143): AVX2, AVX-512, VNNI, BF16, AMX"
        );
    }

    #[test]
    fn cpus_of_unknown_generation_keep_their_model_name() {
        let info = "vendor_id\t: HygonGenuine\ncpu family\t: 24\nmodel\t\t: 1\nmodel name\t: Hygon C86 7185 32-core Processor\n";
        let f = Features {
            avx2_fma: true,
            ..Features::NONE
        };
        assert_eq!(describe(info, f), "Hygon C86 7185 32-core Processor: AVX2");
        assert!(describe("", Features::NONE).ends_with(": portable paths only"));
    }
}
