//! The Python client (python/dpx_client.py, ctypes mirrors of the wire
//! types on the iceoryx2 wheel) drives served policies through OGBench's
//! MuJoCo environments (python/maze_loop.py, python/ogbench_eval.py), and
//! the OGBench data scripts write datasets the trainer reads.

use dpx_shared::CriticKind;
use dpx_tests::{serve_with, unique_service};
use dpx_trainer::data::Dataset;
use dpx_trainer::env::PointMaze;
use dpx_trainer::export::{export, ExportOptions};
use dpx_trainer::learn::{self, LearnConfig};
use dpx_trainer::recipe::{CriticRecipe, Recipe};
use dpx_trainer::train::critic::CriticConfig;
use dpx_trainer::train::engine::Engine;
use dpx_trainer::train::loss::TransitiveLoss;
use dpx_trainer::train::{self, DataSource, RunConfig};
use std::path::Path;
use std::process::Command;

/// `python SCRIPT ARGS..`'s standard output ([`dpx_tests::python`]); the
/// test fails with the script's standard error when the script fails.
fn python(script: &Path, args: &[&str]) -> Vec<u8> {
    let out = Command::new(dpx_tests::python())
        .arg(script)
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{} {args:?} failed (pip install -r scripts/requirements.txt?): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// A training run of `steps` steps on tiny networks, checkpointed at its end:
/// only the shapes of what it trains matter.
fn tiny_run(steps: u64) -> RunConfig {
    RunConfig {
        batch: 32,
        lr: 1e-3,
        checkpoint_every: steps,
        ..RunConfig::new(steps, vec![16, 16], 0, Engine::DEFAULT)
    }
}

#[test]
fn the_python_example_loop_reaches_the_goal_through_the_served_policy() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // Both sides blocking, then both spinning.
    let mut runs = Vec::new();
    for (server_wait, client_flags) in [("block", &[][..]), ("spin", &["--spin"][..])] {
        let service = unique_service("python");
        let _server = serve_with(
            &root.join("models/pointmaze-medium"),
            &service,
            &["--backend", "native-int8", "--wait", server_wait],
        );
        let args = [&["--service", &service, "--task", "1"][..], client_flags].concat();
        let out = python(&root.join("python/maze_loop.py"), &args);
        let r: serde_json::Value = serde_json::from_slice(&out).unwrap();
        eprintln!("{server_wait}: {r}");
        // Task 1 is one the quickstart policy solves every time in the built-in maze.
        assert_eq!(r["success"], true, "{server_wait}: {r}");
        let (steps, held) = (r["steps"].as_u64().unwrap(), r["held"].as_u64().unwrap());
        assert!(
            held * 10 <= steps,
            "{server_wait}: {held} of {steps} steps held the last action"
        );
        runs.push((steps, held));
    }
    // The same seed and the same decisions: the same episode, unless a held
    // action (a late answer) changed its course.
    if runs.iter().all(|&(_, held)| held == 0) {
        assert_eq!(runs[0].0, runs[1].0, "steps, blocking and spinning");
    }
}

/// A Python client started before the server waits for it, as docs/wire.md
/// says a client does, learns the bundle's dims and default N from the
/// service, and gets its answer from a blocking and from a spinning server
/// (a spinning one once had no `requested` event to open); when that server
/// is killed and another starts, the same client ports get answers again.
#[test]
fn a_client_started_before_the_server_gets_its_answer_in_both_wait_modes() {
    use std::io::{BufRead, Write};
    use std::process::Stdio;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let client = "import json, sys\n\
        sys.path.insert(0, sys.argv[1])\n\
        from dpx_client import DpxClient, NoAnswer\n\
        c = DpxClient(sys.argv[2], connect_timeout_s=60.0)\n\
        def ask():\n\
        \x20   r = c.decide([1.0, 2.0], [20.0, 15.0], n=8, timeout_s=10.0)\n\
        \x20   print(json.dumps({'status': r.status, 'n': r.n, 'action_len': r.action_len, 'info': c.info}), flush=True)\n\
        ask()\n\
        sys.stdin.readline()\n\
        ask()\n";
    for wait in ["block", "spin"] {
        let service = unique_service("client-first");
        let mut child = dpx_tests::StopOnDrop::spawn(
            Command::new(dpx_tests::python())
                .args(["-c", client])
                .arg(root.join("python"))
                .arg(&service)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        )
        .expect("python runs");
        std::thread::sleep(std::time::Duration::from_secs(2));
        assert!(
            child.try_wait().unwrap().is_none(),
            "{wait}: the client gave up before the server started"
        );
        let bundle = root.join("models/pointmaze-medium");
        let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut answer = || {
            let mut line = String::new();
            out.read_line(&mut line).unwrap();
            let r: serde_json::Value =
                serde_json::from_str(&line).unwrap_or_else(|e| panic!("{wait}: {e}: {line:?}"));
            let want = serde_json::json!({
                "status": 0, "n": 8, "action_len": 2,
                "info": {"wire_version": 3, "obs_dim": 2, "goal_dim": 2, "action_dim": 2,
                         "default_n": 16, "max_n": 64, "env": "pointmaze-medium"},
            });
            assert_eq!(r, want, "{wait}");
        };
        let (mut first, _err) = serve_with(&bundle, &service, &["--wait", wait]);
        answer();
        // A crash: no cleanup, the client keeps its ports.
        first.kill().unwrap();
        first.wait().unwrap();
        let (_second, _err) = serve_with(&bundle, &service, &["--wait", wait]);
        writeln!(child.stdin.take().unwrap()).unwrap();
        answer();
        let status = child.wait().unwrap();
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(status.success(), "{wait}: {err}");
    }
}

/// The OGBench data scripts, at a tiny size, write files that the trainer's
/// loader (what `dpx data inspect` and training read) takes without warnings,
/// with each environment's widths and fixed-length episodes; a policy
/// trained for a few steps on each, served by `dpx-edge serve`, plays one
/// episode of that environment's first task through `python/ogbench_eval.py`.
#[test]
fn ogbench_data_scripts_and_evaluation_run_on_every_environment() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = tempfile::tempdir().unwrap();
    let (episodes, len) = (2, 60);
    // script, its flags, OGBench environment, observation and action widths
    let cases: [(&str, &[&str], &str, usize, usize); 6] = [
        (
            "gen_ogbench_pointmaze.py",
            &[],
            "pointmaze-medium-navigate-v0",
            2,
            2,
        ),
        (
            "gen_ogbench_manipspace.py",
            &["--env", "cube-single"],
            "cube-single-play-v0",
            28,
            5,
        ),
        (
            "gen_ogbench_manipspace.py",
            &["--env", "puzzle-3x3"],
            "puzzle-3x3-play-v0",
            55,
            5,
        ),
        // The paper's manipulation environments.
        (
            "gen_ogbench_manipspace.py",
            &["--env", "cube-double"],
            "cube-double-play-v0",
            37,
            5,
        ),
        (
            "gen_ogbench_manipspace.py",
            &["--env", "scene"],
            "scene-play-v0",
            40,
            5,
        ),
        (
            "gen_ogbench_manipspace.py",
            &["--env", "puzzle-4x4"],
            "puzzle-4x4-play-v0",
            83,
            5,
        ),
    ];
    for (k, (script, flags, env, obs_dim, action_dim)) in cases.into_iter().enumerate() {
        let file = dir.path().join(format!("{k}.npz"));
        let (episodes_arg, len_arg) = (episodes.to_string(), len.to_string());
        let size = ["--episodes", &episodes_arg, "--episode-len", &len_arg];
        let out_arg = ["--out", file.to_str().unwrap()];
        python(
            &root.join("scripts").join(script),
            &[flags, &size, &out_arg].concat(),
        );
        let data = Dataset::load(&file).unwrap();
        if script == "gen_ogbench_manipspace.py" {
            // Episodes are seeded one by one: two workers write the same rows.
            let split = dir.path().join(format!("{k}-two-workers.npz"));
            let out_arg = ["--out", split.to_str().unwrap(), "--workers", "2"];
            python(
                &root.join("scripts").join(script),
                &[flags, &size, &out_arg].concat(),
            );
            let other = Dataset::load(&split).unwrap();
            assert!(
                other.observations == data.observations
                    && other.actions == data.actions
                    && other.terminals == data.terminals,
                "{env}: --workers 2 wrote other rows"
            );
        }
        let s = data.summary(&file);
        assert_eq!(
            (s.rows, s.episodes, s.episode_len, s.obs_dim, s.action_dim),
            (episodes * len, episodes, [len, len], obs_dim, action_dim),
            "{env}"
        );
        assert_eq!(s.transitions, episodes * (len - 1), "{env}");
        assert!(s.warnings.is_empty(), "{env}: {:?}", s.warnings);

        let bundle = dir.path().join(format!("bundle-{k}"));
        tiny_policy(&data, &file, &bundle, env);
        let service = unique_service("ogbench-eval");
        let _server = serve_with(&bundle, &service, &["--backend", "native-f32"]);
        let eval_args = [
            "--env",
            env,
            "--service",
            &service,
            "--tasks",
            "1",
            "--episodes",
            "1",
            "--n",
            "4",
        ];
        let out = python(&root.join("python/ogbench_eval.py"), &eval_args);
        let r: serde_json::Value = serde_json::from_slice(&out).unwrap();
        // Seeded episodes: the same starts and goals (the manipulation
        // environments' goal scenes included), so the same decisions and steps.
        let again = python(&root.join("python/ogbench_eval.py"), &eval_args);
        let again: serde_json::Value = serde_json::from_slice(&again).unwrap();
        assert_eq!(
            (&r["steps"], &r["score_per_task"]),
            (&again["steps"], &again["score_per_task"]),
            "{env}: the same episode twice"
        );
        eprintln!("{env}: {r}");
        assert_eq!(r["env"], env);
        assert_eq!(r["per_task"].as_array().map(Vec::len), Some(1), "{r}");
        let (steps, held) = (r["steps"].as_u64().unwrap(), r["held"].as_u64().unwrap());
        assert!(
            steps > 0 && held * 10 <= steps,
            "{env}: {held} of {steps} steps held"
        );
        if env.starts_with("pointmaze") {
            critic_field_covers_the_maze(&root, &service);
            data_field_counts_each_episodes_steps(&root, &file, &data);
        }
    }
}

/// `scripts/critic_field.py` asks the service about every free cell of the
/// maze, and only those: a value and a direction there, none on walls.
fn critic_field_covers_the_maze(root: &Path, service: &str) {
    let out = python(
        &root.join("scripts/critic_field.py"),
        &["--service", service, "--task", "4", "--n", "4", "--json"],
    );
    let r: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let (score, pick) = (
        r["score"].as_array().unwrap(),
        r["pick"].as_array().unwrap(),
    );
    // The built-in maze is OGBench's medium maze, cell for cell.
    let maze = PointMaze::new("pointmaze-medium").unwrap();
    assert_eq!(score.len(), 8, "{r}");
    for (i, (scores, picks)) in score.iter().zip(pick).enumerate() {
        let (scores, picks) = (scores.as_array().unwrap(), picks.as_array().unwrap());
        assert_eq!(scores.len(), 8, "row {i}: {r}");
        for (j, (s, p)) in scores.iter().zip(picks).enumerate() {
            if maze.is_wall((i, j)) {
                assert!(s.is_null() && p.is_null(), "wall ({i},{j}): {s} {p}");
            } else {
                assert!(
                    s.as_f64().is_some_and(f64::is_finite),
                    "cell ({i},{j}): {s}"
                );
                assert!(
                    ["<", ">", "^", "v"].contains(&p.as_str().unwrap()),
                    "({i},{j}): {p}"
                );
            }
        }
    }
    assert_eq!(
        (&r["start_ij"], &r["goal_ij"]),
        (&serde_json::json!([6, 5]), &serde_json::json!([6, 1]))
    );
}

/// `scripts/data_field.py` with the first episode's last cell as the goal
/// and percentile 0: per cell, the fewest steps from a visit to the goal's
/// cell later in the same episode, as counted here row by row.
fn data_field_counts_each_episodes_steps(root: &Path, file: &Path, data: &Dataset) {
    let maze = PointMaze::new("pointmaze-medium").unwrap();
    let cell = |r: usize| {
        let o = &data.observations[r * data.obs_dim..];
        maze.xy_cell([o[0] as f64, o[1] as f64])
    };
    let goal = cell(data.final_index[0]);
    // Per row: the first row at or after it in its episode inside the goal's cell.
    let arrivals: Vec<Option<usize>> = (0..data.observations.len() / data.obs_dim)
        .map(|r| (r..=data.final_index[r]).find(|&t| cell(t) == goal))
        .collect();
    let mut fewest = [[None::<usize>; 8]; 8];
    for (r, &arrival) in arrivals.iter().enumerate() {
        if let Some(t) = arrival {
            let (i, j) = cell(r);
            fewest[i][j] = Some(fewest[i][j].map_or(t - r, |f: usize| f.min(t - r)));
        }
    }
    let goal_arg = format!("{},{}", goal.0, goal.1);
    let data_field = |more: &[&str]| -> serde_json::Value {
        let mut args = vec!["--data", file.to_str().unwrap(), "--goal", &goal_arg];
        args.extend_from_slice(more);
        args.extend(["--percentile", "0", "--json"]);
        serde_json::from_slice(&python(&root.join("scripts/data_field.py"), &args)).unwrap()
    };
    let r = data_field(&[]);
    let steps = r["steps"].as_array().unwrap();
    let mut reached = 0;
    for (i, row) in steps.iter().enumerate() {
        for (j, s) in row.as_array().unwrap().iter().enumerate() {
            assert_eq!(
                s.as_f64(),
                fewest[i][j].map(|f| f as f64),
                "cell ({i},{j}), goal {goal:?}: {r}"
            );
            reached += usize::from(fewest[i][j].is_some());
        }
    }
    assert!(reached >= 2, "only {reached} cells reach the goal: {r}");
    assert_eq!(steps[goal.0][goal.1].as_f64(), Some(0.0));

    // --at: the first row's cell, its visits split by their action's
    // direction (">", "v", "<", "^": the quarter of its angle, a diagonal
    // rounded to the even quarter as Python's round does).
    let at = cell(0);
    let mut by_way = [(0usize, None::<usize>); 4];
    for (r, &arrival) in arrivals.iter().enumerate() {
        if let (true, Some(t)) = (cell(r) == at, arrival) {
            let a = &data.actions[r * data.action_dim..];
            let angle = (a[1] as f64).atan2(a[0] as f64);
            let quarters = angle / std::f64::consts::FRAC_PI_2;
            let way = (quarters.round_ties_even() as i64).rem_euclid(4);
            let (visits, fewest) = &mut by_way[way as usize];
            *visits += 1;
            *fewest = Some(fewest.map_or(t - r, |f| f.min(t - r)));
        }
    }
    let r = data_field(&["--at", &format!("{},{}", at.0, at.1)]);
    let mut visits = 0;
    for (arrow, (n, fewest)) in [">", "v", "<", "^"].iter().zip(by_way) {
        let m = &r["moves"][arrow];
        assert_eq!(
            m["visits"].as_u64(),
            Some(n as u64),
            "{arrow} at {at:?}: {r}"
        );
        assert_eq!(
            m["steps"].as_f64(),
            fewest.map(|f| f as f64),
            "{arrow}: {r}"
        );
        visits += n;
    }
    assert!(visits > 0, "no visit of {at:?} reaches {goal:?}: {r}");
}

/// A proposer and transitive critic trained for a few steps on `data`,
/// exported (f32) to `bundle`: only the shapes matter here.
fn tiny_policy(data: &Dataset, file: &Path, bundle: &Path, env: &str) {
    let src = DataSource::of(file).unwrap();
    let cfg = tiny_run(20);
    let runs = bundle.with_extension("runs");
    let proposer = train::proposer::train(data, &src, &cfg, &runs.join("p"), None).unwrap();
    let ccfg = CriticConfig::default_for(CriticKind::Transitive);
    let critic =
        train::critic::train(data, &src, &cfg, &ccfg, None, &runs.join("c"), None).unwrap();
    let opts = ExportOptions {
        env: env.into(),
        default_n: 4,
        flow_steps: dpx_shared::DEFAULT_FLOW_STEPS,
        noise_seed: 0,
    };
    export(&proposer, &critic, &opts, None, bundle).unwrap();
}

/// `dpx bench learn` on a tiny budget: a cube dataset from the data script,
/// every critic and FM-IQL's actor, an N sweep, every evaluation through
/// `dpx-edge serve` and `python/ogbench_eval.py`; `results.json` holds
/// every row with its fields, both plots are drawn, and a second run trains
/// and evaluates nothing again.
#[test]
fn bench_learn_writes_its_results_and_resumes() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("cube.npz");
    python(
        &root.join("scripts/gen_ogbench_manipspace.py"),
        &[
            "--env",
            "cube-single",
            "--episodes",
            "3",
            "--episode-len",
            "80",
            "--out",
            data.to_str().unwrap(),
        ],
    );
    let kinds = [
        CriticKind::Transitive,
        CriticKind::Iql,
        CriticKind::QLearning,
    ];
    let cfg = LearnConfig {
        env: "cube-single-play-v0".into(),
        data,
        out: dir.path().join("learn"),
        seeds: vec![3],
        // Transitive gets its own count, as --critic-steps transitive=30
        // gives it, and the log-distance fit.
        recipe: Recipe {
            proposer: tiny_run(20),
            critics: kinds
                .iter()
                .map(|&k| {
                    let mut config = CriticConfig::default_for(k);
                    let transitive = k == CriticKind::Transitive;
                    if transitive {
                        config.transitive_loss = TransitiveLoss::LogDistance;
                        config.trl_rpg_lambda = Some(2.0);
                    }
                    if k == CriticKind::Iql {
                        config.fm_iql_alpha = Some(2.5);
                    }
                    let run = tiny_run(if transitive { 30 } else { 20 });
                    CriticRecipe { run, config }
                })
                .collect(),
        },
        ns: vec![1, 2, 4],
        random_n: 4,
        episodes: 1,
        sweep_episodes: 1,
        edge_bin: dpx_tests::edge_binary(),
        python: dpx_tests::python(),
        eval_script: root.join("python/ogbench_eval.py"),
    };
    learn::run(&cfg).unwrap();
    let text = std::fs::read_to_string(cfg.out.join("results.json")).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["env"], "cube-single-play-v0");
    assert_eq!(r["seeds"], serde_json::json!([3]));
    assert_eq!(
        r["budget"]["critic_steps"],
        serde_json::json!({"transitive": 30, "iql": 20, "q-learning": 20})
    );
    assert_eq!(r["budget"]["transitive_loss"], "log-distance");
    assert_eq!(r["budget"]["fm_iql_alpha"], 2.5);
    assert_eq!(r["budget"]["trl_rpg_lambda"], 2.0);
    for (k, steps) in [
        ("proposer", 20.0),
        ("transitive", 30.0),
        ("iql", 20.0),
        ("q-learning", 20.0),
    ] {
        let sps = r["budget"]["steps_per_s"][k].as_f64().unwrap();
        let seconds = r["budget"]["train_seconds"][k].as_f64().unwrap();
        assert!(
            sps > 0.0 && (sps * seconds - steps).abs() < 1e-6,
            "{k}: {sps}, {seconds}"
        );
    }
    let rows = r["rows"].as_array().unwrap();
    let find = |method: &str, critic: Option<&str>, n: u64, sweep: bool| {
        rows.iter()
            .find(|x| {
                x["method"] == method
                    && x["critic"].as_str() == critic
                    && x["n"] == n
                    && x["sweep"] == sweep
            })
            .unwrap_or_else(|| panic!("no row {method} {critic:?} N = {n} sweep {sweep}: {text}"))
    };
    let mut expected = vec![find("bc", None, 1, false), find("random", None, 4, false)];
    for k in ["transitive", "iql", "q-learning"] {
        for n in [2, 4] {
            expected.push(find("rerank", Some(k), n, true));
        }
        let table = rows
            .iter()
            .find(|x| x["method"] == "rerank" && x["critic"] == k && x["sweep"] == false)
            .unwrap_or_else(|| panic!("no table row for {k}"));
        assert_eq!(table["checkpoints"], serde_json::json!([0.8, 0.9, 1.0]));
        expected.push(table);
    }
    // Each coupled actor alone and reranked by its own critic: swept, then
    // in the table at N = 1 and at its best N.
    for (rival, critic) in [("fm-iql", "iql"), ("trl-rpg", "transitive")] {
        let reranked = format!("{rival}-rerank");
        expected.push(find(rival, Some(critic), 1, true));
        expected.push(find(&reranked, Some(critic), 2, true));
        expected.push(find(&reranked, Some(critic), 4, true));
        expected.push(find(rival, Some(critic), 1, false));
        let coupled = rows
            .iter()
            .find(|x| x["method"] == reranked.as_str() && x["sweep"] == false)
            .unwrap_or_else(|| panic!("no table row for {reranked}: {text}"));
        assert_eq!(coupled["checkpoints"], serde_json::json!([0.8, 0.9, 1.0]));
        expected.push(coupled);
    }
    assert_eq!(rows.len(), expected.len(), "{text}");
    for x in expected {
        let s = x["success_mean"].as_f64().unwrap();
        assert!(
            (0.0..=1.0).contains(&s) && x["success_std"].as_f64() == Some(0.0),
            "{x}"
        );
        assert_eq!(x["per_task"].as_array().map(Vec::len), Some(5), "{x}");
        assert_eq!(x["episodes_per_task"], 1);
        // The critic's value of the executed pick, per task, where it was asked.
        let scores = x["score_per_task"].as_array().unwrap();
        let asked = x["method"] == "rerank"
            || x["method"] == "fm-iql-rerank"
            || x["method"] == "trl-rpg-rerank";
        let expected = |v: &serde_json::Value| if asked { v.is_f64() } else { v.is_null() };
        assert!(scores.len() == 5 && scores.iter().all(expected), "{x}");
    }

    // The support diagnostic of BC and of each coupled actor at each of the
    // table's checkpoints.
    let support = r["support"].as_array().unwrap();
    let policies: Vec<(&str, f64)> = support
        .iter()
        .map(|x| {
            (
                x["policy"].as_str().unwrap(),
                x["checkpoint"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        policies,
        [
            ("bc", 1.0),
            ("trl-rpg", 0.8),
            ("trl-rpg", 0.9),
            ("trl-rpg", 1.0),
            ("fm-iql", 0.8),
            ("fm-iql", 0.9),
            ("fm-iql", 1.0)
        ]
    );
    for x in support {
        let share = x["outside_mean"].as_f64().unwrap();
        assert!(
            (0.0..=1.0).contains(&share) && x["outside_std"] == 0.0,
            "{x}"
        );
    }
    assert!(cfg.out.join("seed-3/support/support.png").exists());

    for png in ["n-sweep.png", "training.png"] {
        let bytes = std::fs::read(cfg.out.join(png)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000,
            "{png}"
        );
    }

    // Again: every training and evaluation is found, none redone.
    let stamp = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).unwrap();
    let seed = cfg.out.join("seed-3");
    let kept = [
        seed.join("proposer/checkpoint.postcard"),
        seed.join("critic-q-learning/checkpoint.postcard"),
        seed.join("eval/bc-n1.json"),
        seed.join("eval/sweep-iql-n4.json"),
        seed.join("critic-iql/actor/checkpoint.postcard"),
        seed.join("eval/table-fm-iql-n1-80.json"),
        seed.join("critic-transitive/actor/checkpoint.postcard"),
        seed.join("eval/table-trl-rpg-n1-80.json"),
        seed.join("support/support.json"),
    ];
    let before: Vec<_> = kept.iter().map(|p| stamp(p)).collect();
    learn::run(&cfg).unwrap();
    let after: Vec<_> = kept.iter().map(|p| stamp(p)).collect();
    assert_eq!(before, after, "a resumed run redid finished work");
    assert_eq!(
        std::fs::read_to_string(cfg.out.join("results.json")).unwrap(),
        text
    );

    // Without its checkpoints and bundles (what results/ keeps in git), the
    // seed's recorded evaluations and timings still make the same results,
    // and nothing is trained again.
    fn remove_checkpoints(dir: &Path) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_str().unwrap().to_owned();
            if name.starts_with("bundle-") {
                std::fs::remove_dir_all(&path).unwrap();
            } else if path.is_dir() {
                remove_checkpoints(&path);
            } else if name.ends_with(".postcard") {
                std::fs::remove_file(path).unwrap();
            }
        }
    }
    remove_checkpoints(&seed);
    assert!(!seed.join("critic-iql/actor/checkpoint.postcard").exists());
    learn::run(&cfg).unwrap();
    assert_eq!(
        std::fs::read_to_string(cfg.out.join("results.json")).unwrap(),
        text
    );
    assert!(!kept[0].exists(), "the proposer was trained again");
}
