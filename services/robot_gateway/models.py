"""What the gateway serves: a model folder, or the registered version an MLflow alias points to.

``--model NAME@ALIAS`` (or ``models:/NAME@ALIAS``) names a registry alias: the gateway serves the
version it points to and, polled, follows it when it moves. ``--model FOLDER`` serves a checkpoint
or deployment folder as it is. Either way the folder is read by :func:`doorpass.runtime.load_predictor`.

A look at the registry either gets an answer (a version, or "no such model, alias or version") or
does not (connection refused, timeout, a server error): the second is :class:`RegistryUnreachable`,
which the gateway rides out by serving what it has.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.tracking import PolicySourceError, first_line, model_version, resolve_policy_source
from doorpass.wire import ModelName

_ALIASED = re.compile(r"^(?:models:/)?(?P<name>[^@/\s]+)@(?P<alias>[A-Za-z0-9_-]+)$")


_NOT_FOUND_CODES = frozenset({"RESOURCE_DOES_NOT_EXIST", "INVALID_PARAMETER_VALUE"})
"""MLflow's error codes when the registry answered that what was asked for does not exist."""


class ModelError(DoorpassError):
    """The model to serve does not exist, cannot be downloaded, or does not load."""


class RegistryUnreachable(ModelError):
    """The registry gave no answer: the tracking server is down, unreachable, or failing."""


def _registry_answered(error: BaseException) -> bool:
    """Whether ``error`` is the registry's answer that a model, alias or version does not exist
    (rather than a failure to get any answer)."""
    return getattr(error, "error_code", None) in _NOT_FOUND_CODES


@dataclass(frozen=True)
class ModelSpec:
    """``--model`` parsed: a ``folder``, or a registered ``name`` with an ``alias``."""

    text: str
    name: str
    alias: str | None = None
    folder: Path | None = None

    @classmethod
    def parse(cls, text: str) -> ModelSpec:
        path = Path(text).expanduser()
        if path.is_dir():
            return cls(text, name=path.resolve().name, folder=path.resolve())
        found = _ALIASED.match(text)
        if found is None:
            raise ModelError(f"--model {text}: neither a model folder nor NAME@ALIAS (a registered model and its alias)")
        return cls(text, name=found["name"], alias=found["alias"])


@dataclass
class LoadedModel:
    """A predictor ready to serve, and what names it on the wire and in status."""

    predictor: Any
    """A :class:`doorpass.runtime.ChunkPredictor`."""
    model: ModelName
    source: str
    """The folder or artifact URI it was read from."""


class ModelSource:
    """Finds and loads the model ``spec`` names.

    Args:
        spec: what ``--model`` names.
        tracking_uri: the MLflow registry (unused for a folder).
        scratch: a folder this source may fill with downloaded versions.
        device: the torch device models run on (``cpu``, ``cuda``, ``cuda:1``); ONNX deployments
            (``fp32``, ``int8``) load on the CPU only.
    """

    def __init__(self, spec: ModelSpec, tracking_uri: str, scratch: Path, device: str = "cpu") -> None:
        self.spec = spec
        self.tracking_uri = tracking_uri
        self.scratch = scratch
        self.device = device

    @property
    def follows_alias(self) -> bool:
        return self.spec.alias is not None

    def current_version(self) -> str | None:
        """The version the alias points to now (``None`` for a folder); :class:`ModelError` if none,
        :class:`RegistryUnreachable` if the registry did not answer."""
        if self.spec.alias is None:
            return None
        try:
            version = model_version(self.tracking_uri, f"models:/{self.spec.name}@{self.spec.alias}")
        except Exception as error:  # MLflow raises several types for unknown models, aliases, servers
            if not _registry_answered(error):
                raise RegistryUnreachable(
                    f"--model {self.spec.text}: the registry at {self.tracking_uri} does not answer ({first_line(error)})"
                ) from None
            raise ModelError(
                f"--model {self.spec.text}: no version of '{self.spec.name}' has alias '{self.spec.alias}' "
                f"at {self.tracking_uri} ({first_line(error)})"
            ) from None
        return str(version.version)

    def load(self, version: str | None) -> LoadedModel:
        """The predictor of ``version`` (``None``: the folder); :class:`ModelError` naming what failed."""
        from doorpass.runtime import load_predictor

        folder, source = self._local() if version is None else self._download(version)
        label = self.spec.text if version is None else f"version {version} of '{self.spec.name}'"
        try:
            predictor = load_predictor(folder, device=self.device)
        except DoorpassError as error:
            raise ModelError(f"{label} does not load: {error}") from None
        return LoadedModel(predictor, ModelName(self.spec.name, version, self.spec.alias), source)

    def _local(self) -> tuple[Path, str]:
        """(folder, its path) of a folder model: the checkpoint or deployment in it."""
        try:
            folder = resolve_policy_source(str(self.spec.folder), self.tracking_uri, self.scratch / "folder", flag="--model")
        except PolicySourceError as error:
            raise ModelError(str(error)) from None
        return folder, str(folder)

    def _download(self, version: str) -> tuple[Path, str]:
        """(local folder, source URI) of registered ``version``; :class:`RegistryUnreachable` if the
        registry stopped answering (a download cut off by the server going away is retried later)."""
        uri = f"models:/{self.spec.name}/{version}"
        try:
            source = self._source_of(uri, version)
            folder = resolve_policy_source(uri, self.tracking_uri, self.scratch / f"version_{version}", flag="--model")
        except PolicySourceError as error:
            self._source_of(uri, version)  # raises RegistryUnreachable if that is why the download failed
            raise ModelError(str(error)) from None
        return folder, source

    def _source_of(self, uri: str, version: str) -> str:
        """The artifact URI registered ``version`` was made from."""
        try:
            return model_version(self.tracking_uri, uri).source
        except Exception as error:  # MLflow raises several types for unknown versions and servers
            if not _registry_answered(error):
                raise RegistryUnreachable(
                    f"version {version} of '{self.spec.name}': the registry at {self.tracking_uri} does not answer "
                    f"({first_line(error)})"
                ) from None
            raise ModelError(f"version {version} of '{self.spec.name}': {first_line(error)}") from None
