"""The fit report: cross-validation scores of the candidates and the held-out figures next to ranking by FLOPs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: the quality bar of the shipped predictor (held-out Kendall tau, and better than ranking by FLOPs)
TAU_BAR = 0.7


@dataclass(frozen=True)
class ModelScore:
    """Cross-validated score of one candidate model on the training split."""

    name: str
    rmse: float
    kendall_tau: float
    #: whether its parameters serialize to arrays (only those can be chosen)
    serializable: bool

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {
            "name": self.name,
            "rmse": self.rmse,
            "kendall_tau": self.kendall_tau,
            "serializable": self.serializable,
        }


@dataclass(frozen=True)
class PredictorReport:
    """How well the fitted predictor ranks the held-out split, next to ranking by FLOPs."""

    model: str
    seed: int
    n_train: int
    n_test: int
    rmse: float
    kendall_tau: float
    spearman_rho: float
    flops_rmse: float
    flops_kendall_tau: float
    flops_spearman_rho: float
    cv: tuple[ModelScore, ...] = field(default_factory=tuple)
    #: held-out figures at each run resolution, for a predictor conditioned on it (the headline is their mean)
    per_resolution: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def meets_bar(self) -> bool:
        """Held-out Kendall tau >= 0.7 and better than the FLOPs ranking (tau and rho)."""
        return (
            self.kendall_tau >= TAU_BAR
            and self.kendall_tau > self.flops_kendall_tau
            and self.spearman_rho > self.flops_spearman_rho
        )

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (with ``meets_bar``)."""
        return {
            "model": self.model,
            "seed": self.seed,
            "n_train": self.n_train,
            "n_test": self.n_test,
            "rmse": self.rmse,
            "kendall_tau": self.kendall_tau,
            "spearman_rho": self.spearman_rho,
            "flops_rmse": self.flops_rmse,
            "flops_kendall_tau": self.flops_kendall_tau,
            "flops_spearman_rho": self.flops_spearman_rho,
            "meets_bar": self.meets_bar,
            "cv": [s.to_json() for s in self.cv],
            **({"per_resolution": self.per_resolution} if self.per_resolution else {}),
        }

    @classmethod
    def from_json(cls, data: Any, where: str = "report") -> PredictorReport:
        """Parse ``to_json`` output; ``ValueError`` naming ``where`` on bad input."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: must be an object")
        try:
            cv = tuple(
                ModelScore(str(s["name"]), float(s["rmse"]), float(s["kendall_tau"]), bool(s["serializable"]))
                for s in data.get("cv", [])
            )
            return cls(
                model=str(data["model"]),
                seed=int(data["seed"]),
                n_train=int(data["n_train"]),
                n_test=int(data["n_test"]),
                rmse=float(data["rmse"]),
                kendall_tau=float(data["kendall_tau"]),
                spearman_rho=float(data["spearman_rho"]),
                flops_rmse=float(data["flops_rmse"]),
                flops_kendall_tau=float(data["flops_kendall_tau"]),
                flops_spearman_rho=float(data["flops_spearman_rho"]),
                cv=cv,
                per_resolution={
                    str(k): {str(m): float(v) for m, v in d.items()}
                    for k, d in (data.get("per_resolution") or {}).items()
                },
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{where}: malformed report ({type(exc).__name__}: {exc})") from exc

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [
            f"model {self.model} (seed {self.seed}, {self.n_train} train / {self.n_test} held out)",
            f"  predictor   RMSE {self.rmse:.4f} px  Kendall tau {self.kendall_tau:.3f}  Spearman rho {self.spearman_rho:.3f}",
            f"  FLOPs rank  RMSE {self.flops_rmse:.4f} px  Kendall tau {self.flops_kendall_tau:.3f}  "
            f"Spearman rho {self.flops_spearman_rho:.3f}",
            f"  bar (tau >= {TAU_BAR} and better than FLOPs): {'met' if self.meets_bar else 'NOT met'}",
        ]
        for res, d in self.per_resolution.items():
            lines.insert(
                2 + len(lines) - 4,
                f"    run at {res}: RMSE {d['rmse']:.4f} px  Kendall tau {d['kendall_tau']:.3f}  "
                f"(FLOPs tau {d['flops_kendall_tau']:.3f})",
            )
        lines.append("  cross-validation on the training split:")
        for s in self.cv:
            note = "" if s.serializable else "  (reference only: not serializable)"
            lines.append(f"    {s.name:<13} RMSE {s.rmse:.4f}  tau {s.kendall_tau:.3f}{note}")
        return "\n".join(lines)
