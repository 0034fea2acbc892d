"""``--backend-option`` values of the link backends (``serial``, ``mocap``): the backend's own
fields, and the rest as fields of the ``net`` section."""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from softarm.net.config import Net

M = TypeVar("M", bound=BaseModel)


def split_options(model: type[M], cfg: Any, options: dict[str, Any], what: str) -> tuple[M, Net]:
    """``(own, net)``: the keys of ``model`` validated as ``model``, the others over
    ``cfg.net``.

    Raises
    ------
    ValueError
        ``"<what> option <field>: <reason>"`` for a missing, unknown or out-of-range value.
    """
    own = {k: v for k, v in options.items() if k in model.model_fields}
    rest = {k: v for k, v in options.items() if k not in own}
    try:
        return model.model_validate(own), Net.model_validate({**cfg.net.model_dump(), **rest})
    except ValidationError as exc:
        bad = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"{what} option {bad}") from None
