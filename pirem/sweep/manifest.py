"""Sweep manifests: which specs and seeds regenerate which thesis table or figure.

A manifest (``experiments/thesis.yaml``) declares its profiles (``quick``, ``full``)
and groups specs into studies; each study names what it regenerates and the seeds
per profile, and a spec line may override those seeds.  :func:`load_manifest`
validates the YAML like every spec (unknown keys are errors) and :func:`plan_runs`
resolves one profile into its (spec, seed) runs, checking that every spec file exists
and validates (merged with the base files it ``extends``; a base file itself is no spec to run).  Problems are raised as :class:`ManifestError`, one line each.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..spec import SpecError, is_base_file, load_spec


class ManifestError(ValueError):
    """A manifest that cannot be used; ``lines`` holds one message per problem."""

    def __init__(self, lines: list[str], source: str | None = None):
        self.lines = list(lines)
        self.source = source
        super().__init__("\n".join(f"{source}: {line}" if source else line for line in self.lines))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


Seeds = dict[str, list[int]]


class SpecLine(_Strict):
    """A spec file (relative to the manifest's folder) with its own seeds per profile."""

    spec: str
    seeds: Seeds


class Study(_Strict):
    """Specs that together regenerate thesis tables or figures (``"table 3.1"``)."""

    regenerates: list[str] = Field(min_length=1)
    seeds: Seeds = Field(default_factory=dict, description="seeds per profile; a profile not named skips the study")
    specs: list[str | SpecLine] = Field(min_length=1)

    @field_validator("regenerates")
    @classmethod
    def _labels(cls, v: list[str]) -> list[str]:
        bad = [s for s in v if not (s.split(" ", 1)[0] in ("table", "figure") and " " in s)]
        if bad:
            raise ValueError(f"expected entries like 'table 3.1' or 'figure 3.12' (got {bad[0]!r})")
        return v


class Manifest(_Strict):
    profiles: dict[str, str] = Field(min_length=1, description="profile name -> what it is for")
    studies: dict[str, Study] = Field(min_length=1)


@dataclass(frozen=True)
class PlannedRun:
    """One (spec, seed) of a sweep: its run folder name and resolved spec."""

    name: str
    spec_path: str
    seed: int
    study: str
    spec: dict[str, Any]


def _format(err: ValidationError) -> list[str]:
    lines = []
    for e in err.errors():
        if "str" in e["loc"] and isinstance(e["input"], dict):
            continue  # a spec line given as a mapping: its SpecLine errors say what is wrong
        loc = ".".join(str(p) for p in e["loc"] if p not in ("str", "SpecLine")) or "<root>"
        msg = "unknown key (misspelt?)" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}")
    return list(dict.fromkeys(lines))


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest YAML; profile names used by studies must be declared."""
    path = Path(path)
    if not path.is_file():
        raise ManifestError([f"manifest file not found: {path}"])
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ManifestError([f"not a readable YAML file: {str(exc).splitlines()[0]}"], str(path)) from None
    if not isinstance(data, dict):
        raise ManifestError([f"the manifest must be a mapping, got {type(data).__name__}"], str(path))
    try:
        manifest = Manifest.model_validate(data)
    except ValidationError as err:
        raise ManifestError(_format(err), str(path)) from None
    lines = []
    for name, study in manifest.studies.items():
        for i, line in enumerate(study.specs):
            for loc, seeds in ((f"studies.{name}", study.seeds),
                               (f"studies.{name}.specs.{i}", line.seeds if isinstance(line, SpecLine) else {})):
                lines += [f"{loc}.seeds.{p}: unknown profile (declared: {', '.join(manifest.profiles)})"
                          for p in seeds if p not in manifest.profiles]
    if lines:
        raise ManifestError(list(dict.fromkeys(lines)), str(path))
    return manifest


def plan_runs(manifest: Manifest, root: Path, profile: str, source: str | None = None) -> list[PlannedRun]:
    """The runs of ``profile``: every spec (relative to ``root``) under each of its seeds.

    Run folders are named ``<spec name>-s<seed>``; a (spec, seed) listed twice runs once,
    and two different specs with the same name are an error.
    """
    if profile not in manifest.profiles:
        raise ManifestError([f"--profile {profile!r}: the manifest declares {', '.join(manifest.profiles)}"], source)
    runs: dict[str, PlannedRun] = {}
    lines: list[str] = []
    for study_name, study in manifest.studies.items():
        for i, line in enumerate(study.specs):
            rel, seeds = (line.spec, line.seeds) if isinstance(line, SpecLine) else (line, study.seeds)
            if profile not in seeds:
                continue
            path = root / rel
            if is_base_file(path):
                lines.append(f"studies.{study_name}.specs.{i}: {rel} is a base file (a spec's extends: target, "
                             "named _*.yaml), not a runnable spec; list the specs that extend it")
                continue
            try:
                spec = load_spec(path)
            except SpecError as exc:
                lines += [f"studies.{study_name}.specs.{i}: {rel}: {msg}" for msg in exc.lines]
                continue
            for seed in seeds[profile]:
                run_spec = spec.model_copy(update={"seed": seed})
                run = PlannedRun(f"{spec.name}-s{seed}", str(path), seed, study_name, run_spec.model_dump(mode="json"))
                other = runs.setdefault(run.name, run)
                if other.spec != run.spec:
                    lines.append(f"studies.{study_name}.specs.{i}: {rel} and {other.spec_path} are both named "
                                 f"{spec.name!r}; run folders need distinct spec names")
    if not lines and not runs:
        lines.append(f"--profile {profile!r} names no run (no study or spec line gives it seeds)")
    if lines:
        raise ManifestError(list(dict.fromkeys(lines)), source)
    return list(runs.values())
