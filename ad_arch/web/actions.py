"""What the page may ask the server to do, checked before anything is done: :func:`parse_action`, :class:`Actions`.

A request from the browser (a WebSocket text message or the body of ``POST /api/action``) is one
JSON object with an ``op``: ``schema`` (a skill's parameter schema, for the form), ``activate``,
``deactivate``, or ``sim`` (the simulator's ``reset``, ``pause`` or ``resume`` service). A message
that is not such an object is refused with an error naming what was wrong, and nothing is done.

Activation parameters are checked by the skill's own parameter model when the skill's class can
be loaded here (its plugin is installed), giving one error per field for the form; the skill
validates them again when it is activated, and a refusal's reason is shown as it came.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from schemas import Message
from schemas.codec import describe_validation_error
from schemas.robot import SimClock
from schemas.sim import NoArguments, SimInfo, SimResetRequest

from ..client import ActivationHandle, Client
from ..errors import ActivationRefused, ADError, MissingExtra, RegistryError, WebRequestError
from ..registry import skill_class
from ..skill import Skill


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str | int | None = None


class SchemaRequest(_Request):
    op: Literal["schema"]
    skill: str = Field(min_length=1)


class ActivateRequest(_Request):
    op: Literal["activate"]
    skill: str = Field(min_length=1)
    params: dict[str, Any] = Field(default_factory=dict)


class DeactivateRequest(_Request):
    op: Literal["deactivate"]
    skill: str = Field(min_length=1)


class SimRequest(_Request):
    op: Literal["sim"]
    service: Literal["reset", "pause", "resume"]


WebRequest = Annotated[SchemaRequest | ActivateRequest | DeactivateRequest | SimRequest, Field(discriminator="op")]
_REQUEST: TypeAdapter[WebRequest] = TypeAdapter(WebRequest)


class ActionResult(BaseModel):
    """The answer to one request: ``ok``, or an ``error`` and, for a form, an error per field."""

    type: Literal["result"] = "result"
    id: str | int | None = None
    op: str
    ok: bool
    error: str = ""
    field_errors: dict[str, str] = Field(default_factory=dict)
    value: dict[str, Any] | None = None


def parse_action(text: str | bytes) -> WebRequest:
    """The request in ``text``, or WebRequestError saying what is wrong with it."""
    try:
        data = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WebRequestError(f"the message is not JSON ({exc}); send an object such as "
                         '{"op": "activate", "skill": "approach", "params": {}}') from None
    if not isinstance(data, dict):
        raise WebRequestError(f"the message must be a JSON object with an 'op', got {type(data).__name__}")
    try:
        return _REQUEST.validate_python(data)
    except ValidationError as exc:
        raise WebRequestError(f"not a valid action: {describe_validation_error(exc)}; 'op' is one of schema, "
                         "activate, deactivate, sim") from None


def field_errors(exc: ValidationError) -> dict[str, str]:
    """One message per field path (``a.b``); errors of the whole model under ``""``."""
    errors: dict[str, str] = {}
    for err in exc.errors(include_url=False):
        where = ".".join(str(p) for p in err["loc"])
        errors[where] = f"{errors[where]}; {err['msg']}" if where in errors else err["msg"]
    return errors


def _loadable(skill: str) -> type[Skill] | None:
    try:
        return skill_class(skill)
    except (RegistryError, MissingExtra, ImportError):
        return None


class Actions:
    """Carries out parsed requests with the web server's client (blocking: call from a worker thread)."""

    def __init__(self, client: Client, *, timeout: float = 3.0) -> None:
        self.client = client
        self.timeout = timeout
        self._handles: list[ActivationHandle] = []

    def close(self) -> None:
        for handle in self._handles:
            handle.close()
        self._handles = []

    def run(self, request: WebRequest) -> ActionResult:
        try:
            if isinstance(request, SchemaRequest):
                return self._schema(request)
            if isinstance(request, ActivateRequest):
                return self._activate(request)
            if isinstance(request, DeactivateRequest):
                report = self.client.deactivate(request.skill, timeout=self.timeout, reason="from the web view")
                return ActionResult(id=request.id, op=request.op, ok=True, value=report.model_dump(mode="json"))
            return self._sim(request)
        except ADError as exc:
            return ActionResult(id=request.id, op=request.op, ok=False, error=str(exc))

    def _schema(self, request: SchemaRequest) -> ActionResult:
        cls = _loadable(request.skill)
        if cls is None:
            return ActionResult(id=request.id, op=request.op, ok=True,
                                value={"skill": request.skill, "schema": None,
                                       "note": f"the class of {request.skill!r} is not installed here: "
                                               "give its parameters as JSON"})
        return ActionResult(id=request.id, op=request.op, ok=True,
                            value={"skill": request.skill, "schema": cls.params.model_json_schema()})

    def _activate(self, request: ActivateRequest) -> ActionResult:
        cls = _loadable(request.skill)
        if cls is not None:
            try:
                cls.params.model_validate(request.params)
            except ValidationError as exc:
                return ActionResult(id=request.id, op=request.op, ok=False, field_errors=field_errors(exc),
                                    error=f"invalid parameters for {request.skill}: {describe_validation_error(exc)}")
        try:
            handle = self.client.activate(request.skill, request.params, timeout=self.timeout)
        except ActivationRefused as exc:
            return ActionResult(id=request.id, op=request.op, ok=False, error=str(exc))
        # The handle stays open until its activation ends (closed at the next request after that):
        # closing it at once loses the final report under the secure profile's access rules.
        for ended in [h for h in self._handles if h.final is not None]:
            ended.close()
            self._handles.remove(ended)
        self._handles.append(handle)
        return ActionResult(id=request.id, op=request.op, ok=True,
                            value={"skill": request.skill, "activation_id": handle.activation_id})

    def _sim(self, request: SimRequest) -> ActionResult:
        key = self.client.keys.sim_ctl(request.service)
        payload: Message = SimResetRequest() if request.service == "reset" else NoArguments()
        reply_cls: type[Message] = SimInfo if request.service == "reset" else SimClock
        answers = self.client.query(key, payload, reply_cls, timeout=self.timeout)
        if not answers:
            return ActionResult(id=request.id, op=request.op, ok=False,
                                error=f"nothing answered {key}: is the simulator running (`ad alive sim`)?")
        return ActionResult(id=request.id, op=request.op, ok=True, value=answers[0].model_dump(mode="json"))
