//! The numeric constants of a team, as the constant tuning ([`crate::tune`]) sees them: the `Const` leaves of
//! every tree, in tree order and then prefix order. Changing their values keeps the shape of every tree, so the
//! complexity objective (a constant costs 1 whatever its value) is unchanged.

use super::{Node, Team, Tree};

impl Team {
    /// The values of the constant leaves, tree by tree, in prefix order.
    pub fn constants(&self) -> Vec<f64> {
        self.trees
            .iter()
            .flat_map(|t| t.nodes().iter())
            .filter_map(|n| match *n {
                Node::Const(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    /// The team with its constant leaves set to `values` (in [`Team::constants`]'s order), or `None` when
    /// `values` has another length or a value that is not finite (a tree holds finite constants only).
    pub(crate) fn with_constants(&self, values: &[f64]) -> Option<Team> {
        if values.len() != self.constants().len() {
            return None;
        }
        let mut next = values.iter();
        let trees = self
            .trees
            .iter()
            .map(|t| {
                let nodes = t
                    .nodes()
                    .iter()
                    .map(|n| match n {
                        Node::Const(_) => Node::Const(*next.next().expect("the lengths were checked")),
                        other => *other,
                    })
                    .collect();
                Tree::new(nodes).ok()
            })
            .collect::<Option<Vec<Tree>>>()?;
        Some(Team { trees })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Node::*;

    #[test]
    fn constants_are_read_and_written_in_tree_then_prefix_order() {
        let team = Team {
            trees: vec![
                Tree::new(vec![Add, Const(1.5), Mul, Var(0), Const(-2.0)]).unwrap(),
                Tree::new(vec![Var(1)]).unwrap(),
                Tree::new(vec![Const(3.0)]).unwrap(),
            ],
        };
        assert_eq!(team.constants(), vec![1.5, -2.0, 3.0]);
        let tuned = team.with_constants(&[0.5, 4.0, -1.0]).unwrap();
        assert_eq!(tuned.constants(), vec![0.5, 4.0, -1.0]);
        assert_eq!(tuned.trees[0].nodes(), &[Add, Const(0.5), Mul, Var(0), Const(4.0)]);
        assert_eq!(tuned.trees[1], team.trees[1]);
        assert_eq!(tuned.complexity(), team.complexity());
        assert!(
            team.with_constants(&[1.0, 2.0]).is_none(),
            "a length mismatch is refused"
        );
        assert!(team.with_constants(&[1.0, f64::NAN, 2.0]).is_none(), "a NaN is refused");
    }
}
