"""The one Gaussian belief chain (thesis 2.2.2-2.2.4, 2.6): blocks and their combinators.

Every block maps a Gaussian with tangents (:class:`~pirem.belief.tangents.Belief`, batched
``m (B,n)``, ``s (B,n,n)``, optionally ``dm (B,n,K)``, ``ds (B,n,n,K)`` w.r.t. ``K``
parameters) to the moments ``(M, S, C = cov[x, y])`` of its output and their tangents
(:class:`~pirem.belief.tangents.Moments`); :func:`~pirem.belief.tangents.joint` chains
them (PILCO's ``conCat``).  Policy search carries tangents w.r.t. the policy parameters,
belief-space iLQR the unit tangents of the packed belief and the control (its Jacobians):
:mod:`pirem.belief.chain` holds the steps both call.
"""
from .blocks import (affine_control, constants_first, expected_cost, gp_moments, linear_prior, next_state,
                     policy_moments, trig_features)
from .chain import (gp_transition_input, packed_jacobian, policy_step_input, residual_increment, residual_input,
                    superposed_belief, unit_tangents)
from .tangents import Belief, Moments, joint

__all__ = ["Belief", "Moments", "joint", "trig_features", "policy_moments", "affine_control", "constants_first",
           "gp_moments", "linear_prior", "next_state", "expected_cost", "policy_step_input", "residual_input",
           "gp_transition_input", "superposed_belief", "residual_increment", "unit_tangents", "packed_jacobian"]
