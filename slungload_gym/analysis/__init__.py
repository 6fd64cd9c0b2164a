"""The paper's stability analysis (Sections V–VI) reproduced from the package's own code.

Nothing here is a hand-typed matrix. The closed-loop Jacobian is obtained by differentiating
the package's vector fields (:func:`slungload_gym.dynamics.f_x`, :func:`~slungload_gym.dynamics.f_xbar`)
under the package's controller (:class:`slungload_gym.control.PaperController`) in the paper's
minimal coordinates, and everything else (chain polynomials, Routh columns, the critical
attitude gain, the root loci of Figs. 3–4) is derived from that Jacobian.

Coordinates (documented order of the Jacobian's rows and columns):

* no attitude loop, (16), 11 states: ``z = (p_x, p_y, p_z, v_x, v_y, v_z, φ, θ, ω_φ, ω_θ)`` then ``ξ``;
* first-order attitude loop, Section VI, 13 states: the same ten, then the angles ``(φ̄, θ̄)`` of
  the thrust direction r by the same chart (8) (E2), then ``ξ``.

At the equilibrium the three axes decouple (the similarity transform P of Section V):
x ↔ ``(p_x, v_x, θ, ω_θ[, θ̄])``, y ↔ ``(p_y, v_y, φ, ω_φ[, φ̄])``, z ↔ ``(p_z, v_z, ξ)``.

Sign conventions follow the package (see ``docs/ERRATA.md``): the k_θ term of (14) as printed
(E4), so the paper's (18)–(19), (26)–(27) read −k_θ; the integral as negative feedback (E6).

Hand-derived reference polynomials (used only to cross-check, and by the figures' captions):

* z chain (17): ``s³ + k_v,z s² + k_p,z s + k_i,z``;
* horizontal, no lag (E4): ``s⁴ + k_v s³ + (k_p − k_θ + w²) s² + (g/L) k_v s + (g/L) k_p``;
* horizontal, lag (E7): ``s⁵ + k̄ s⁴ + (w² + k̄ k_v) s³ + k̄ (w² + k_p − k_θ) s² + k̄ (g/L) k_v s + k̄ (g/L) k_p``.

Split by topic: :mod:`.linearization`, :mod:`.routh`, :mod:`.attitude_gain`. The figures
(Figs. 3–4), the report and the ``slungload analyze`` CLI live in
:mod:`slungload_baselines.analysis_report`.
"""

from __future__ import annotations

from .attitude_gain import *  # noqa: F401,F403
from .attitude_gain import __all__ as _attitude_gain_all
from .linearization import *  # noqa: F401,F403
from .linearization import __all__ as _linearization_all
from .routh import *  # noqa: F401,F403
from .routh import __all__ as _routh_all

__all__ = [*_linearization_all, *_routh_all, *_attitude_gain_all]

