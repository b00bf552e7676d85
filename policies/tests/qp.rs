//! The dense QP helper: projections with known closed forms, infeasible problems and
//! malformed input as clear errors.

use direx_policies::{PolicyError, conic_program, quadratic_program};

fn identity(n: usize) -> Vec<f64> {
    (0..n * n)
        .map(|k| if k / n == k % n { 1.0 } else { 0.0 })
        .collect()
}

#[test]
fn a_point_is_projected_onto_a_half_space_and_a_hyperplane() {
    // min ½‖x − c‖² = ½xᵀx − cᵀx + const subject to aᵀx ≤ b: x = c − max(0, aᵀc − b)/‖a‖² a.
    let c = [2.0, -1.0, 0.5];
    let a = vec![1.0, 2.0, -1.0];
    let q: Vec<f64> = c.iter().map(|v| -v).collect();
    let ac: f64 = a.iter().zip(&c).map(|(a, c)| a * c).sum();
    let aa: f64 = a.iter().map(|v| v * v).sum();
    // aᵀc = −0.5: the point lies exactly on the boundary for b = −0.5, where the constraint
    // is weakly active (no strict complementarity) and an interior-point method's accuracy
    // drops to about 1e-6.
    for (b, tol) in [(-2.0, 1e-11), (-0.5, 1e-5), (0.0, 1e-11), (3.0, 1e-11)] {
        let x = quadratic_program(&identity(3), &q, &[], &[(a.clone(), b)]).unwrap();
        let t = (ac - b).max(0.0) / aa;
        for i in 0..3 {
            assert!((x[i] - (c[i] - t * a[i])).abs() <= tol, "b {b}: {x:?}");
        }
    }
    // As an equality the projection lands on the plane from either side.
    for b in [-2.0, 3.0] {
        let x = quadratic_program(&identity(3), &q, &[(a.clone(), b)], &[]).unwrap();
        let t = (ac - b) / aa;
        for i in 0..3 {
            assert!((x[i] - (c[i] - t * a[i])).abs() <= 1e-8, "b {b}: {x:?}");
        }
    }
    // Only P's upper triangle is read: a lower triangle of garbage changes nothing.
    let mut p = vec![2.0, 1.0, 1.0, 2.0];
    let want = quadratic_program(&p, &[1.0, -3.0], &[], &[(vec![1.0, 1.0], 0.5)]).unwrap();
    p[2] = 1e3;
    let got = quadratic_program(&p, &[1.0, -3.0], &[], &[(vec![1.0, 1.0], 0.5)]).unwrap();
    assert_eq!(got, want);
}

#[test]
fn infeasible_and_malformed_problems_are_errors_naming_the_problem() {
    let infeasible = quadratic_program(
        &identity(1),
        &[0.0],
        &[],
        &[(vec![1.0], 0.0), (vec![-1.0], -1.0)],
    );
    match infeasible {
        Err(PolicyError::ProgramFailed { status }) => {
            assert!(status.contains("Infeasible"), "{status}")
        }
        other => panic!("{other:?}"),
    }
    let short = quadratic_program(&identity(2), &[0.0; 3], &[], &[]).unwrap_err();
    assert!(
        short.to_string().contains("4 entries for 3 variables"),
        "{short}"
    );
    let nan = quadratic_program(&identity(2), &[f64::NAN, 0.0], &[], &[]).unwrap_err();
    assert!(nan.to_string().contains("non-finite"), "{nan}");
    let row = quadratic_program(&identity(2), &[0.0; 2], &[], &[(vec![1.0], 0.0)]).unwrap_err();
    assert!(
        row.to_string()
            .contains("inequality 0 has 1 coefficients for 2"),
        "{row}"
    );
    let eq = quadratic_program(
        &identity(2),
        &[0.0; 2],
        &[(vec![1.0, f64::INFINITY], 0.0)],
        &[],
    )
    .unwrap_err();
    assert!(
        eq.to_string().contains("equality 0 has a non-finite"),
        "{eq}"
    );
}

#[test]
fn a_linear_objective_over_a_ball_ends_on_its_boundary_towards_the_objective() {
    // min −cᵀx s.t. ‖x‖ ≤ r: x = r c/‖c‖. The cone's rows are (0, r) and (−eᵢ, 0).
    let (c, r) = ([3.0, -4.0, 12.0], 0.5);
    let q: Vec<f64> = c.iter().map(|v| -v).collect();
    let mut ball = vec![(vec![0.0; 3], r)];
    ball.extend((0..3).map(|i| {
        let mut a = vec![0.0; 3];
        a[i] = -1.0;
        (a, 0.0)
    }));
    let x = conic_program(&[], &q, &[], &[], &[ball], 1e-10).unwrap();
    for i in 0..3 {
        assert!((x[i] - r * c[i] / 13.0).abs() < 1e-8, "{x:?}");
    }
}

#[test]
fn a_sum_of_norms_is_minimised_at_the_geometric_median() {
    // min Σ ‖x − pⱼ‖ over the corners of an equilateral triangle: the centroid (the Fermat
    // point), as min Σ tⱼ with ‖x − pⱼ‖ ≤ tⱼ in the variables (x₁, x₂, t₁, t₂, t₃).
    let h = 3f64.sqrt() / 2.0;
    let corners = [[0.0, 0.0], [1.0, 0.0], [0.5, h]];
    let row = |i: usize, v: f64| {
        let mut a = vec![0.0; 5];
        a[i] = v;
        a
    };
    let cones: Vec<Vec<(Vec<f64>, f64)>> = corners
        .iter()
        .enumerate()
        .map(|(j, p)| {
            vec![
                (row(2 + j, -1.0), 0.0),
                (row(0, 1.0), p[0]),
                (row(1, 1.0), p[1]),
            ]
        })
        .collect();
    let q = [0.0, 0.0, 1.0, 1.0, 1.0];
    let x = conic_program(&[], &q, &[], &[], &cones, 1e-10).unwrap();
    assert!(
        (x[0] - 0.5).abs() < 1e-7 && (x[1] - h / 3.0).abs() < 1e-7,
        "{x:?}"
    );
    // Each distance is 1/√3; their sum is the program's value.
    let value: f64 = x[2..].iter().sum();
    assert!((value - 3f64.sqrt()).abs() < 1e-7, "{value}");
}

#[test]
fn malformed_cones_are_errors_naming_them() {
    let one_row = conic_program(&[], &[1.0], &[], &[], &[vec![(vec![0.0], 1.0)]], 1e-8);
    match one_row {
        Err(PolicyError::InvalidConstraints(m)) => assert!(m.contains("cone 0 has 1 rows"), "{m}"),
        other => panic!("{other:?}"),
    }
    let short = conic_program(
        &[],
        &[1.0, 0.0],
        &[],
        &[],
        &[vec![(vec![0.0, 0.0], 1.0), (vec![1.0], 0.0)]],
        1e-8,
    );
    match short {
        Err(PolicyError::InvalidConstraints(m)) => {
            assert!(m.contains("cone row 1 has 1 coefficients"), "{m}")
        }
        other => panic!("{other:?}"),
    }
    // Unbounded: min x − t over |x| ≤ t falls without end along x = −t, t → ∞.
    let unbounded = conic_program(
        &[],
        &[1.0, -1.0],
        &[],
        &[],
        &[vec![(vec![0.0, -1.0], 0.0), (vec![-1.0, 0.0], 0.0)]],
        1e-8,
    );
    assert!(
        matches!(unbounded, Err(PolicyError::ProgramFailed { .. })),
        "{unbounded:?}"
    );
}
