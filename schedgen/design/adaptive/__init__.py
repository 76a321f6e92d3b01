"""Adaptive augmentation of the LQR PI baseline: design data and adaptive laws (chapter 30.5).

What is computed, in the chapter's equation numbers
---------------------------------------------------
Servo system (30.81) of a loop on ``x = (e_yI, x_p)`` (``n = p + n_p`` states, ``m`` inputs):

    dx/dt = A x + B Lambda (u + f(x)) + B_c y_cmd,
    A = [[0, C_p], [0, A_p]],  B = [D_p; B_p],  B_c = [-I; 0],

with ``B = [D_p; B_p]`` (not the chapter's ``[0; B_p]``: a regulated output such as ``nz`` has
``D_p != 0``), ``Lambda`` diagonal > 0 unknown (lost control effectiveness) and
``f(x) = Theta_d^T Phi_d(x)`` a matched uncertainty. The baseline ``u_bl = -K_servo x`` is the
stored servomechanism gain, and its ideal closed loop ``A_cl = A - B K_servo``, ``B_cl = B_c``
(30.84)-(30.86) is the adaptive reference model.

Per grid point (batched over a leading axis ``N``, :func:`adaptive_design`):

* ``P`` of the Lyapunov equation ``A_cl^T P + P A_cl = -Q`` (30.63) -- the MRAC law's weight;
* ``P_nu`` of the ARE ``P_nu A_cl^T + A_cl P_nu - P_nu R_nu^-1 P_nu + Q_nu = 0`` (30.97) with
  ``Q_nu = Q_0 + (nu+1)/nu I``, ``R_nu = nu/(nu+1) I`` (30.98), and the observer gain
  ``L_nu = P_nu R_nu^-1 = (1 + 1/nu) P_nu`` (30.96), (30.99) -- the observer-based law's data;
* the products the laws need, ``P B`` and ``P_nu^-1 B``; the residual of every equation; ``min
  eig P``, ``max Re eig A_cl``, ``max Re eig (A_cl - L_nu)`` (30.100);
* the projection bounds ``theta_max`` per input channel (Table 30.3) and the dead-zone radius
  ``e_0`` (30.72).

The adaptive law (Tables 30.1-30.4), batched over points (:func:`theta_dot`,
:func:`theta_step`)::

    u       = u_bl - Theta^T Phi(x)                                  (augmentation form)
    dTheta  = mu(||e||) Proj_Gamma(Theta, Phi e^T W B - sigma Theta - sigma_e ||e^T W B|| Theta)
    W       = P (mode "mrac", Table 30.1)  or  P_nu^-1 (mode "observer", Table 30.4)
    e       = x - x_m,  dx_m/dt = A_cl x_m + B_cl y_cmd + L (x - x_m) + B u_ff,
    L       = 0 ("mrac")  or  L_nu ("observer", 30.91).

Sign convention (derived, and tested in ``tests/test_adaptive.py``)
-------------------------------------------------------------------
Writing ``A = A_cl + B K_servo`` and ``u = -K_servo x + u_ff - Theta^T Phi`` in (30.81)::

    dx/dt = A_cl x + B u_ff + B_c y_cmd + B Lambda (Theta*^T Phi - Theta^T Phi),
    Theta*^T Phi = (Lambda^-1 - I) K_servo x - (Lambda^-1 - I) u_ff + Theta_d^T Phi_d.

So the ideal parameters are ``K_servo^T (Lambda^-1 - I)`` on the state block,
``-(Lambda^-1 - I)`` on the feed-forward block and ``Theta_d`` elsewhere
(:func:`ideal_parameters`); ``Theta = 0`` is the baseline exactly. With ``Delta = Theta -
Theta*`` the error obeys ``de/dt = A_m e - B Lambda Delta^T Phi`` (``A_m = A_cl - L``), which is
(30.93)-(30.95); the Lyapunov function ``V = e^T W e + tr(Lambda Delta^T Gamma^-1 Delta)``
(30.62), (30.104) has::

    dV/dt = -e^T Q_W e - 2 e^T W B Lambda Delta^T Phi + 2 tr(Lambda Delta^T Gamma^-1 dTheta),

``Q_W = -(A_m^T W + W A_m)`` (``= Q`` by 30.63, ``= R_nu^-1 + P_nu^-1 Q_nu P_nu^-1`` by 30.103).
Since ``tr(Lambda Delta^T Phi e^T W B) = e^T W B Lambda Delta^T Phi``, the choice
``dTheta = +Gamma Phi e^T W B`` cancels the cross term and ``dV/dt = -e^T Q_W e <= 0`` (30.69),
(30.108). This is the sign of Table 30.1's ``Theta`` law and of (30.107), because both write the
uncertainty as ``-Theta^T Phi`` in ``u``. The chapter's gains ``K_x``, ``K_r`` of (30.56)-(30.57)
enter ``u`` with a *plus* sign (``u = +K_x^T x``), hence their *minus* laws (30.68); (30.87)-(30.92)
instead write ``A_ref = A - B Lambda K_x^T`` and absorb ``K_x`` into ``Theta`` with a minus sign in
``u`` -- the form used here, with ``Theta(0) = 0`` instead of ``Theta(0) = K_lqr``. (30.93)'s
``Theta - Theta^T`` is a typo for ``Theta - Theta*``.

Discrete time (the controller at rate ``1/dt``)
------------------------------------------------
:func:`theta_step` is forward Euler of the continuous law at the sample (what a flight computer
does with ``e[k]``, ``Phi[k]``: the law is a pure integrator), followed by a radial clip onto
``||theta|| <= theta_max`` that removes the ``O(dt^2)`` outward drift of an Euler step along the
projection boundary. The reference model is *not* Euler-stepped: :func:`discrete_reference` /
:func:`reference_step` give its exact sampled-data form (surfaces held over the sample), stable
for any ``nu`` and equal to the sampled baseline loop, so ``Theta(0) = 0`` with the nominal
aircraft reproduces the baseline at every sample.

Solvers
-------
Both matrix equations are solved batched over points with numpy: the Lyapunov equation (30.63) by
its Kronecker (vectorized) form, one ``n^2 x n^2`` solve per point (``n <= ~10`` here); the ARE
(30.97) from the stable eigenvectors of its Hamiltonian ``[[A_cl^T, -R_nu^-1], [-Q_nu, -A_cl]]``
(the dual CARE with ``a = A_cl^T``, ``b = I``) followed by two Newton-Kleinman steps (Kronecker
Lyapunov solves) that take the residual to round-off. Any point whose relative residual is still
above :data:`RESIDUAL_TOL` is re-solved with :func:`scipy.linalg.solve_continuous_are` (Schur
method on the dual form) before it is judged.

Units
-----
Everything is in the loop's model units (angles rad, rates rad/s, surfaces deg, time s). ``Q``,
``Q_0`` (default identity) make ``V`` a pure number in those units; the rate ``Gamma_k`` of
regressor block ``k`` then has units ``([u] / [Phi_k])**2`` per unit of ``V``: e.g. deg^2/rad^2
for an angle entry of the state block, deg^2 for the bias. "The same Gamma" in both modes is not
the same effective rate: ``P`` and ``P_nu^-1`` weight ``e`` very differently (``P_nu -> I`` as
``nu -> 0``).
"""

from schedgen.design.adaptive.data import (
    AdaptiveDesign,
    adaptive_design,
    dead_zone_radius,
    ideal_parameters,
    lyapunov_margin,
    servo_system,
    theta_max_bound,
)
from schedgen.design.adaptive.law import (
    DiscreteReference,
    augmentation,
    dead_zone,
    discrete_reference,
    law_coefficients,
    projection,
    reference_derivative,
    reference_step,
    reference_zoh,
    theta_dot,
    theta_step,
)
from schedgen.design.adaptive.regressor import (
    BLOCKS,
    HURWITZ_TOL,
    MODES,
    MODIFICATIONS,
    RESIDUAL_TOL,
    LoopInfo,
    Regressor,
    RegressorTerm,
    make_regressor,
    parse_regressor_term,
    phi,
)
from schedgen.design.adaptive.spec import AdaptiveSpec, parse_adaptive

__all__ = ['MODES', 'MODIFICATIONS', 'BLOCKS', 'RESIDUAL_TOL', 'HURWITZ_TOL', 'RegressorTerm', 'Regressor', 'AdaptiveSpec', 'AdaptiveDesign', 'LoopInfo', 'parse_adaptive', 'parse_regressor_term', 'make_regressor', 'servo_system', 'adaptive_design', 'theta_max_bound', 'dead_zone_radius', 'lyapunov_margin', 'ideal_parameters', 'phi', 'augmentation', 'projection', 'dead_zone', 'theta_dot', 'theta_step', 'reference_derivative', 'reference_zoh', 'DiscreteReference', 'discrete_reference', 'reference_step', 'law_coefficients']
