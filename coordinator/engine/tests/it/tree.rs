//! Tree GP genomes end to end: random initialisation, variation within the height limit, compiled bytecode
//! equal to the tree interpreter bit for bit (through the real VM and the wire format), and exact
//! simplification.

use gprl_core::bytecode::{ActionKind, Limits, Program, Vm};
use gprl_core::rng::{PortableRng, below, rng_from_seed, uniform};
use gprl_engine::genome::tree::init::{Method, generate};
use gprl_engine::genome::tree::{ConstNoise, FunctionSet, Node, Team, Tree, TreeConfig, variation};
use proptest::prelude::*;

/// Same f64 bit for bit; any NaN equals any NaN (payloads are not part of the semantics).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Values that hit every protected branch and IEEE corner: NaN, ±inf, ±0, the guards' thresholds.
const SPECIAL: [f64; 20] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e-4,
    -1e-4,
    1.0000000000000002e-4,
    1e-5,
    -1e-5,
    32.0,
    -32.0,
    31.999999999999996,
    1.0,
    -1.0,
    1e300,
    -1e300,
    5e-324,
    f64::MAX,
    f64::MIN_POSITIVE,
];

/// A random input vector: a third special values, a third tiny (near the guards), a third ordinary.
fn random_inputs(n: usize, rng: &mut PortableRng) -> Vec<f64> {
    (0..n)
        .map(|_| match below(rng, 3) {
            0 => SPECIAL[below(rng, SPECIAL.len() as u64) as usize],
            1 => uniform(rng, -2e-4, 2e-4),
            _ => uniform(rng, -25.0, 25.0),
        })
        .collect()
}

fn config(set: FunctionSet) -> TreeConfig {
    TreeConfig {
        function_set: set,
        ..TreeConfig::default()
    }
}

/// A team evolved for a few rounds of mutation and crossover, so it has deeper, irregular trees.
fn evolved_team(n_trees: usize, n_inputs: usize, cfg: &TreeConfig, rng: &mut PortableRng) -> Team {
    let mut a = Team::random(n_trees, n_inputs, cfg, rng);
    let mut b = Team::random(n_trees, n_inputs, cfg, rng);
    for _ in 0..12 {
        let (x, y) = a.crossover(&b, cfg, rng);
        a = x.mutate(n_inputs, cfg, rng);
        b = y;
    }
    a
}

fn depth_of_leaves(t: &Tree) -> Vec<u32> {
    let mut pending = vec![0u32];
    let mut leaves = Vec::new();
    for n in t.nodes() {
        let d = pending.pop().unwrap();
        if n.arity() == 0 {
            leaves.push(d);
        }
        pending.extend(std::iter::repeat_n(d + 1, n.arity()));
    }
    leaves
}

#[test]
fn initial_trees_have_the_configured_depths() {
    let cfg = TreeConfig {
        function_set: FunctionSet::Extended,
        ..TreeConfig::default()
    };
    let mut rng = rng_from_seed(1);
    let mut seen_full = [0u32; 5];
    let mut seen_grow = [0u32; 5];
    for _ in 0..2000 {
        let full = generate(Method::Full, 1, 4, 4, &cfg, &mut rng);
        let leaves = depth_of_leaves(&full);
        assert!(
            leaves.iter().all(|&d| d == full.height()),
            "full tree with uneven leaves: {full}"
        );
        seen_full[full.height() as usize] += 1;
        let grow = generate(Method::Grow, 1, 4, 4, &cfg, &mut rng);
        assert!(
            (1..=4).contains(&grow.height()),
            "grow height {} out of [1, 4]: {grow}",
            grow.height()
        );
        seen_grow[grow.height() as usize] += 1;
        assert!(grow.max_input().is_none_or(|i| i < 4));
    }
    assert_eq!(seen_full[0], 0);
    assert!(
        seen_full[1..].iter().all(|&n| n > 400),
        "heights uniform in [1, 4]: {seen_full:?}"
    );
    assert_eq!(seen_grow[0], 0);
    assert!(seen_grow[1..].iter().all(|&n| n > 50), "{seen_grow:?}");
    // Mutation subtrees: depth 0 (a terminal) is allowed.
    let heights: Vec<u32> = (0..300)
        .map(|_| generate(Method::Full, 0, 2, 3, &cfg, &mut rng).height())
        .collect();
    for h in 0..=2 {
        assert!(heights.contains(&h), "mutation depth {h} never drawn");
    }
    // Teams: one tree per output, constants in range, a mix of both methods.
    let team = Team::random(3, 4, &cfg, &mut rng);
    assert_eq!(team.trees.len(), 3);
    let consts = (0..200)
        .flat_map(|_| Team::random(1, 2, &cfg, &mut rng).trees)
        .flat_map(|t| t.nodes().to_vec())
        .filter_map(|n| if let Node::Const(c) = n { Some(c) } else { None })
        .collect::<Vec<_>>();
    assert!(consts.len() > 50 && consts.iter().all(|c| (-20.0..20.0).contains(c)));
    assert!(consts.iter().any(|&c| c < -10.0) && consts.iter().any(|&c| c > 10.0));
}

#[test]
fn generation_is_reproducible_from_the_seed() {
    let cfg = config(FunctionSet::Extended);
    let a = evolved_team(2, 5, &cfg, &mut rng_from_seed(42));
    let b = evolved_team(2, 5, &cfg, &mut rng_from_seed(42));
    let c = evolved_team(2, 5, &cfg, &mut rng_from_seed(43));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn constant_mutation_moves_exactly_one_constant() {
    let cfg = TreeConfig {
        p_const_mutation: 1.0,
        ..TreeConfig::default()
    };
    let tree: Tree = "add(mul(3.0, x0), sub(x1, -7.5))".parse().unwrap();
    let mut rng = rng_from_seed(5);
    let mut moved_each = [0u32; 2];
    for _ in 0..200 {
        let child = variation::mutate_tree(&tree, 2, &cfg, &mut rng);
        let diffs: Vec<usize> = (0..tree.len())
            .filter(|&i| tree.nodes()[i] != child.nodes().get(i).copied().unwrap_or(Node::Add))
            .collect();
        assert_eq!(child.len(), tree.len());
        assert_eq!(diffs.len(), 1, "{child}");
        assert!(matches!(child.nodes()[diffs[0]], Node::Const(_)));
        moved_each[usize::from(diffs[0] == 6)] += 1;
    }
    assert!(
        moved_each.iter().all(|&n| n > 50),
        "both constants get picked: {moved_each:?}"
    );
    // No constant: falls back to subtree mutation, which still changes the tree (mostly).
    let plain: Tree = "add(x0, x1)".parse().unwrap();
    let changed = (0..50)
        .filter(|_| variation::mutate_tree(&plain, 2, &cfg, &mut rng) != plain)
        .count();
    assert!(changed > 25, "{changed}");
}

#[test]
fn relative_constant_noise_moves_every_constant_by_its_own_scale() {
    let cfg = TreeConfig {
        p_const_mutation: 1.0,
        const_sigma: 0.1,
        const_noise: ConstNoise::RelativeAll,
        ..TreeConfig::default()
    };
    let tree: Tree = "add(mul(3.0, x0), sub(0.0, if(x1, -200.0, 1e-3)))".parse().unwrap();
    let consts = |t: &Tree| -> Vec<f64> {
        t.nodes()
            .iter()
            .filter_map(|n| if let Node::Const(c) = n { Some(*c) } else { None })
            .collect()
    };
    let before = consts(&tree);
    let mut rng = rng_from_seed(11);
    let mut largest_step = vec![0.0f64; before.len()];
    for _ in 0..300 {
        let child = variation::mutate_tree(&tree, 2, &cfg, &mut rng);
        // Same shape: only the constants' values move.
        assert_eq!(child.len(), tree.len());
        for (a, b) in tree.nodes().iter().zip(child.nodes()) {
            assert_eq!(std::mem::discriminant(a), std::mem::discriminant(b), "{child}");
        }
        let after = consts(&child);
        for (k, (b, a)) in before.iter().zip(&after).enumerate() {
            if *b == 0.0 {
                assert_eq!(*a, 0.0, "a constant of 0 has no scale and stays");
            } else {
                assert_ne!(a, b, "every constant moves: {child}");
                largest_step[k] = largest_step[k].max((a - b).abs() / b.abs());
            }
        }
    }
    // Steps are relative: about 0.1·|v| each (a largest of 300 draws beyond 0.6·|v| is a 6-sigma event).
    for (k, step) in largest_step.iter().enumerate() {
        if before[k] != 0.0 {
            assert!(
                (0.15..0.6).contains(step),
                "constant {} moved by at most {step}·|v|",
                before[k]
            );
        }
    }
}

#[test]
fn point_mutation_replaces_one_node_by_one_of_the_same_arity() {
    let cfg = TreeConfig {
        function_set: FunctionSet::Extended,
        p_const_mutation: 0.0,
        p_point_mutation: 1.0,
        ..TreeConfig::default()
    };
    let tree: Tree = "add(mul(3.0, x0), if(sin(x1), exp(x2), div(x0, 2.5)))".parse().unwrap();
    let mut rng = rng_from_seed(12);
    let mut changed_at = vec![0u32; tree.len()];
    for _ in 0..2000 {
        let child = variation::mutate_tree(&tree, 3, &cfg, &mut rng);
        assert_eq!(child.len(), tree.len(), "{child}");
        let diffs: Vec<usize> = (0..tree.len())
            .filter(|&i| tree.nodes()[i] != child.nodes()[i])
            .collect();
        assert!(diffs.len() <= 1, "{tree} -> {child}");
        for &i in &diffs {
            assert_eq!(tree.nodes()[i].arity(), child.nodes()[i].arity(), "{tree} -> {child}");
            changed_at[i] += 1;
        }
    }
    assert_eq!(
        changed_at[0], 0,
        "the root is never replaced (DEAP's mutNodeReplacement)"
    );
    // Every other node is reached; `if` (the only function of arity 3) can only be replaced by itself.
    for (i, n) in tree.nodes().iter().enumerate().skip(1) {
        if *n == Node::If {
            assert_eq!(changed_at[i], 0);
        } else {
            assert!(changed_at[i] > 20, "node {i} ({n:?}) changed {} times", changed_at[i]);
        }
    }
    // A tree of one node has no non-root node: subtree mutation instead, which (mostly) changes it.
    let single: Tree = "x0".parse().unwrap();
    let changed = (0..50)
        .filter(|_| variation::mutate_tree(&single, 3, &cfg, &mut rng) != single)
        .count();
    assert!(changed > 25, "{changed}");
}

#[test]
fn the_mutation_mix_splits_one_draw_between_the_three_operators() {
    let cfg = TreeConfig {
        p_const_mutation: 0.2,
        p_point_mutation: 0.32,
        ..TreeConfig::default()
    };
    // Two constants in distinct places: a constant mutation changes one constant and nothing else; a point
    // mutation changes one node and keeps the length; anything else here is a subtree mutation.
    let tree: Tree = "add(mul(3.0, x0), sub(x1, -7.5))".parse().unwrap();
    let mut rng = rng_from_seed(13);
    let (mut constant, mut point, mut other) = (0u32, 0u32, 0u32);
    let n = 5000;
    for _ in 0..n {
        let child = variation::mutate_tree(&tree, 2, &cfg, &mut rng);
        let diffs: Vec<usize> = if child.len() == tree.len() {
            (0..tree.len())
                .filter(|&i| tree.nodes()[i] != child.nodes()[i])
                .collect()
        } else {
            vec![usize::MAX, usize::MAX]
        };
        let only_a_constant_moved = diffs.len() == 1
            && matches!((tree.nodes()[diffs[0]], child.nodes()[diffs[0]]), (Node::Const(a), Node::Const(b)) if (a - b).abs() < 5.0);
        if only_a_constant_moved {
            constant += 1;
        } else if diffs.len() == 1 && tree.nodes()[diffs[0]].arity() == child.nodes()[diffs[0]].arity() {
            point += 1;
        } else {
            other += 1;
        }
    }
    // A point mutation may draw a fresh constant close to the old one, or a subtree mutation may look like
    // either; the shares are the probabilities to within a few points.
    let share = |k: u32| f64::from(k) / f64::from(n);
    assert!((share(constant) - 0.2).abs() < 0.04, "constant {}", share(constant));
    assert!((share(point) - 0.32).abs() < 0.06, "point {}", share(point));
    assert!((share(other) - 0.48).abs() < 0.08, "subtree {}", share(other));
}

#[test]
fn over_height_offspring_are_replaced_by_their_parent() {
    let cfg = TreeConfig {
        max_height: 4,
        ..TreeConfig::default()
    };
    let mut chain = "x0".to_string();
    for _ in 0..4 {
        chain = format!("sub({chain}, x1)");
    }
    let deep: Tree = chain.parse().unwrap(); // Height 4: the limit.
    let mut rng = rng_from_seed(9);
    let mut kept = 0;
    for _ in 0..300 {
        let (a, b) = variation::one_point_crossover(&deep, &deep, &cfg, &mut rng);
        assert!(a.height() <= 4 && b.height() <= 4);
        kept += usize::from(a == deep);
        let m = variation::subtree_mutation(&deep, 2, &cfg, &mut rng);
        assert!(m.height() <= 4);
    }
    assert!(
        kept > 0 && kept < 300,
        "some swaps exceed the limit and revert, others fit: {kept}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    #[test]
    fn variation_keeps_teams_valid_and_within_the_height_limit(
        seed in any::<u64>(),
        n_trees in 1usize..4,
        n_inputs in 0usize..8,
        extended in any::<bool>(),
        max_height in 4u32..18,
    ) {
        let set = if extended { FunctionSet::Extended } else { FunctionSet::Classic };
        let cfg = TreeConfig { function_set: set, max_height, ..TreeConfig::default() };
        prop_assert!(cfg.validate().is_ok());
        let mut rng = rng_from_seed(seed);
        let mut pop: Vec<Team> = (0..6).map(|_| Team::random(n_trees, n_inputs, &cfg, &mut rng)).collect();
        for _ in 0..30 {
            let i = below(&mut rng, pop.len() as u64) as usize;
            let j = below(&mut rng, pop.len() as u64) as usize;
            let (a, b) = pop[i].crossover(&pop[j], &cfg, &mut rng);
            // Each child differs from its parent in at most the crossed tree.
            prop_assert!(a.trees.iter().zip(&pop[i].trees).filter(|(x, y)| x != y).count() <= 1);
            let m = b.mutate(n_inputs, &cfg, &mut rng);
            prop_assert!(m.trees.iter().zip(&b.trees).filter(|(x, y)| x != y).count() <= 1);
            pop[i] = a;
            pop[j] = m;
        }
        let allowed = set.functions();
        for team in &pop {
            prop_assert_eq!(team.trees.len(), n_trees);
            for t in &team.trees {
                prop_assert!(Tree::new(t.nodes().to_vec()).is_ok());
                prop_assert!(t.height() <= max_height.max(cfg.init_depth_max), "height {} > {}", t.height(), max_height);
                prop_assert!(t.max_input().is_none_or(|i| usize::from(i) < n_inputs));
                for n in t.nodes() {
                    prop_assert!(n.arity() == 0 || allowed.contains(n), "{:?} not in {:?}", n, set);
                }
                // The prefix text is lossless.
                prop_assert_eq!(&t.to_string().parse::<Tree>().unwrap(), t);
            }
            prop_assert_eq!(team.complexity(), team.trees.iter().map(Tree::complexity).sum::<u32>());
            let json = serde_json::to_string(team).unwrap();
            prop_assert_eq!(&serde_json::from_str::<Team>(&json).unwrap(), team);
        }
    }
}

#[test]
fn compiled_bytecode_equals_the_tree_interpreter_bit_for_bit() {
    let mut rng = rng_from_seed(2024);
    let mut checked = 0usize;
    for case in 0..400 {
        let set = if case % 2 == 0 {
            FunctionSet::Extended
        } else {
            FunctionSet::Classic
        };
        let cfg = config(set);
        // Few inputs make constant subtrees (folded at compile time) common.
        let n_inputs = 1 + (case % 4);
        let (kind, n_trees) = match case % 3 {
            0 => (ActionKind::Discrete2, 1),
            1 => (ActionKind::DiscreteN, 3),
            _ => (ActionKind::Continuous, 2),
        };
        let team = evolved_team(n_trees, n_inputs, &cfg, &mut rng);
        let program = team.compile(n_inputs, kind);
        program.validate(&Limits::default()).unwrap();
        // Through the wire format, as a worker receives it.
        let decoded = Program::decode(&program.encode(), &Limits::default()).unwrap();
        assert_eq!(decoded, program);
        let mut vm = Vm::new(&decoded);
        let mut out = vec![0.0; n_trees];
        for _ in 0..50 {
            let inputs = random_inputs(n_inputs, &mut rng);
            let expect = team.eval(&inputs);
            vm.eval(&inputs, &mut out);
            for k in 0..n_trees {
                assert!(
                    same(out[k], expect[k]),
                    "tree {k} = {} at {inputs:?}: VM {} vs tree {}",
                    team.trees[k],
                    out[k],
                    expect[k]
                );
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 400 * 50);
}

#[test]
fn simplification_preserves_every_output_bit_for_bit() {
    let mut rng = rng_from_seed(77);
    let mut shrunk = 0;
    for case in 0..600 {
        let set = if case % 2 == 0 {
            FunctionSet::Extended
        } else {
            FunctionSet::Classic
        };
        let n_inputs = 1 + case % 3;
        let team = evolved_team(2, n_inputs, &config(set), &mut rng);
        let simple = team.simplified();
        assert!(simple.complexity() <= team.complexity());
        assert!(simple.features().is_subset(&team.features()));
        assert_eq!(simple.simplified(), simple, "simplification is idempotent");
        shrunk += usize::from(simple.complexity() < team.complexity());
        for _ in 0..40 {
            let inputs = random_inputs(n_inputs, &mut rng);
            let (a, b) = (team.eval(&inputs), simple.eval(&inputs));
            for k in 0..2 {
                assert!(
                    same(a[k], b[k]),
                    "{} -> {} at {inputs:?}: {} vs {}",
                    team.trees[k],
                    simple.trees[k],
                    a[k],
                    b[k]
                );
            }
        }
    }
    assert!(
        shrunk > 50,
        "random trees often have constant subtrees to fold: {shrunk}"
    );
}

#[test]
fn features_and_complexity_of_a_hand_built_team() {
    let team = Team {
        trees: vec![
            "if(x3, div(x1, 2.0), x3)".parse().unwrap(),
            "sin(log(exp(x0)))".parse().unwrap(),
        ],
    };
    assert_eq!(team.features().into_iter().collect::<Vec<_>>(), vec![0, 1, 3]);
    assert_eq!(team.complexity(), (5 + 1 + 2 + 1 + 1 + 1) + (4 + 3 + 3 + 1));
    let v = team.eval(&[1.0, 3.0, 0.0, 0.5]);
    assert_eq!(v, vec![1.5, 1f64.exp().ln().sin()]);
}

#[test]
fn config_defaults_follow_the_authors_code_and_bad_values_are_named() {
    let cfg: TreeConfig = toml::from_str("").unwrap();
    assert_eq!(cfg, TreeConfig::default());
    assert_eq!(
        (
            cfg.init_depth_min,
            cfg.init_depth_max,
            cfg.mutation_depth_min,
            cfg.mutation_depth_max
        ),
        (1, 4, 0, 2)
    );
    assert_eq!(
        (cfg.max_height, cfg.const_min, cfg.const_max, cfg.p_const_mutation),
        (17, -20.0, 20.0, 0.3)
    );
    assert_eq!(cfg.function_set, FunctionSet::Classic);
    let ext: TreeConfig = toml::from_str("function_set = \"extended\"\nconst_sigma = 0.5").unwrap();
    assert_eq!((ext.function_set, ext.const_sigma), (FunctionSet::Extended, 0.5));
    assert!(toml::from_str::<TreeConfig>("max_hieght = 3").is_err());
    let check = |cfg: TreeConfig, needle: &str| {
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains(needle), "{err} should mention {needle}");
    };
    let d = TreeConfig::default();
    check(TreeConfig { init_depth_min: 5, ..d }, "init_depth");
    check(
        TreeConfig {
            mutation_depth_max: 11,
            max_height: 20,
            ..d
        },
        "mutation_depth_max",
    );
    check(TreeConfig { max_height: 3, ..d }, "max_height");
    check(
        TreeConfig {
            const_min: f64::NAN,
            ..d
        },
        "const_min",
    );
    check(
        TreeConfig {
            const_min: 5.0,
            const_max: 1.0,
            ..d
        },
        "const",
    );
    check(TreeConfig { const_sigma: -1.0, ..d }, "const_sigma");
    check(
        TreeConfig {
            p_const_mutation: 1.5,
            ..d
        },
        "p_const_mutation",
    );
    check(
        TreeConfig {
            p_point_mutation: -0.1,
            ..d
        },
        "p_point_mutation",
    );
    check(
        TreeConfig {
            p_const_mutation: 0.7,
            p_point_mutation: 0.4,
            ..d
        },
        "p_const_mutation + p_point_mutation",
    );
    // The options off are not written, so configurations written before them read the same.
    let written = toml::to_string(&d).unwrap();
    assert!(
        !written.contains("p_point_mutation") && !written.contains("const_noise"),
        "{written}"
    );
    let code: TreeConfig = toml::from_str("p_point_mutation = 0.32\nconst_noise = \"relative_all\"").unwrap();
    assert_eq!(
        (code.p_point_mutation, code.const_noise),
        (0.32, ConstNoise::RelativeAll)
    );
    assert!(toml::from_str::<TreeConfig>("const_noise = \"relative\"").is_err());
}
