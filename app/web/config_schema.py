"""``ConfigOut``: the documented shape of ``GET``/``PUT /api/config``, made from ``Settings``.

Built from the settings model's own fields (types, defaults, descriptions), so a setting
added to ``app/config.py`` appears in the API's schema with no second list to keep in step.
The one difference is the write token, shown masked (``"***"``) or null.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from app.config import Settings


class _ConfigBase(BaseModel):
    model_config = ConfigDict(extra="allow")


def _fields() -> dict[str, Any]:
    fields: dict[str, Any] = {}
    for name, info in Settings.model_fields.items():
        if name == "auth_token":
            fields[name] = (str | None, Field(None, description="'***' when a token is set"))
            continue
        default: Any = ... if info.is_required() else info.get_default(
            call_default_factory=True)
        fields[name] = (info.annotation, Field(default, description=info.description))
    return fields


ConfigOut: type[BaseModel] = create_model(
    "ConfigOut", __base__=_ConfigBase,
    __doc__="The running configuration (every key of the config file).", **_fields())
