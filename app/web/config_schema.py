"""``ConfigOut``: the documented shape of ``GET``/``PUT /api/config``, made from ``Settings``.

Built from the settings model's own fields (types, defaults, descriptions), so a setting
added to ``app/config.py`` appears in the API's schema with no second list to keep in step.
The one difference is the secrets (the write token, ``mqtt.password``), shown masked
(``"***"``) or null.
"""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, SecretStr, create_model
from pydantic.fields import FieldInfo

from app.config import Settings


class _ConfigBase(BaseModel):
    model_config = ConfigDict(extra="allow")


def _is_secret(annotation: Any) -> bool:
    return annotation is SecretStr or SecretStr in typing.get_args(annotation)


def _public(model: type[BaseModel]) -> type[BaseModel]:
    """A table such as ``[mqtt]`` as the API shows it: its secrets masked (``"***"``)."""
    if not any(_is_secret(f.annotation) for f in model.model_fields.values()):
        return model
    fields: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        if _is_secret(info.annotation):
            fields[name] = (str | None, Field(None, description="'***' when set"))
        else:
            fields[name] = (info.annotation, Field(_default(info), description=info.description))
    return create_model(f"{model.__name__}Out", **fields)


def _default(info: FieldInfo) -> Any:
    return ... if info.is_required() else info.get_default(call_default_factory=True)


def _fields() -> dict[str, Any]:
    fields: dict[str, Any] = {}
    for name, info in Settings.model_fields.items():
        if name == "auth_token":
            fields[name] = (str | None, Field(None, description="'***' when a token is set"))
            continue
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            annotation = _public(annotation)
        fields[name] = (annotation, Field(_default(info), description=info.description))
    return fields


ConfigOut: type[BaseModel] = create_model(
    "ConfigOut", __base__=_ConfigBase,
    __doc__="The running configuration (every key of the config file).", **_fields())
