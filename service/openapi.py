"""The OpenAPI contract: every status a route can answer with its error body, /metrics as Prometheus
text, and the request schema with the rules the server enforces, this server's limits among them.

API keys appear (security schemes, 401 and 403) only where the server has api_keys set. Pydantic's
schema of MotionRequest says what one field allows. The rules across fields are added here, as one
whole request schema per person count (at most max_persons): person_texts has exactly that many
entries, and each target is one of its whole forms: one of those persons, a frame or a time, a position
or a contact with another of them; and either a text (with its duration, at most max_duration) or a
timeline of segments (each with that many person_texts). Three rules depend on the duration and stay in
the descriptions only, since JSON Schema cannot compare or add values: a target's frame lies in the clip
(below duration x fps), its time at most the duration, and the segments' durations add up to at most
max_duration.
"""

from __future__ import annotations

import copy

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from service.schemas import ErrorBody
from service.settings import Settings

RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before retrying", "schema": {"type": "integer"}}}
ERRORS = {
    400: "the body is not JSON in UTF-8",
    401: "an API key is needed (the server has api_keys set)",
    403: "the API key is not valid",
    413: "the body is larger than max_body_bytes (a rig upload's file: max_rig_bytes); the connection is closed",
    415: "the body is not sent as JSON (Content-Type: application/json)",
    422: "the request breaks a rule of the contract or this server's limits; `fields` names each field and rule",
    408: "the request body took longer than body_timeout to arrive; the connection is closed",
    404: "no such job (it never existed, was deleted, belongs to another API key, or its result expired) or rig "
    "(never uploaded, or expired)",
    409: "the job has not finished yet; retry after Retry-After",
    429: "this server's queue, its job store, or this API key's concurrent motions, are full",
    500: "an internal failure; the message carries the request id that the server's log also has",
    503: "the model is not loaded yet, or the server is too busy to finish this request within request_timeout",
    504: "the motion took longer than request_timeout",
}


def error_responses(*codes: int) -> dict:
    return {
        code: {
            "model": ErrorBody,
            "description": ERRORS[code],
            **({"headers": RETRY_AFTER} if code in (409, 429, 503) else {}),
        }
        for code in codes
    }


ERROR_RESPONSES = error_responses(401, 403, 500, 503)
MOTION_RESPONSES = {
    200: {
        "content": {"model/gltf-binary": {}, "text/plain": {}, "application/zip": {}},
        "description": "JSON (the schema below), a GLB file, a BVH file or a zip of one BVH per person",
    },
    **error_responses(400, 401, 403, 408, 413, 415, 422, 429, 500, 503, 504),
}
MOTION_RESPONSES[200]["content"]["text/event-stream"] = {}
MOTION_RESPONSES[200]["description"] += "; with Accept: text/event-stream, progress events and then the motion"
JOB_RESPONSES = error_responses(401, 403, 404, 500, 503)
JOB_RESULT_RESPONSES = {
    200: {
        "content": {"application/json": {}, "model/gltf-binary": {}, "text/plain": {}, "application/zip": {}},
        "description": "the finished job's motion, in its format",
    },
    **error_responses(401, 403, 404, 409, 500, 503, 504),
}
JOB_CHUNK_RESPONSES = {
    200: {"description": "the chunk's frames (JSON)"},
    **error_responses(401, 403, 404, 409, 500, 503),
}
METRICS_RESPONSE = {
    200: {
        "content": {"text/plain": {"schema": {"type": "string"}}},
        "description": "Prometheus text exposition format",
    },
    **error_responses(401, 403, 500),
}


def nullable(schema: dict) -> dict:
    return {"anyOf": [schema, {"type": "null"}]}


def present(option: dict) -> dict:
    """The non-null alternative of a pydantic `X | None` property."""
    return next(alternative for alternative in option["anyOf"] if alternative.get("type") != "null")


def target_variants(target: dict, joint_ref: dict, persons: int) -> list[dict]:
    """Every whole form a target can take among `persons` persons: its person, a frame or a time, a
    position or a contact with another of the persons. Whole schemas, not constraints beside the base
    one, so that a generator drawing from one alternative draws a valid target."""
    variants = []
    for person in range(persons):
        for moment, other_moment in (("frame", "time"), ("time", "frame")):
            for place, other_place in (("position", "contact"), ("contact", "position")):
                variant = {key: copy.deepcopy(value) for key, value in target.items() if key != "allOf"}
                properties = variant["properties"]
                properties["person"] = {"type": "integer", "const": person}
                properties[moment] = present(properties[moment])
                properties[other_moment] = {"type": "null"}
                properties[other_place] = {"type": "null"}
                if place == "contact":
                    contact = copy.deepcopy(joint_ref)
                    contact["properties"]["person"] = {
                        "type": "integer",
                        "minimum": 0,
                        "maximum": persons - 1,
                        "not": {"const": person},
                    }
                    properties["contact"] = contact
                else:
                    properties["position"] = present(properties["position"])
                variant["required"] = ["person", "joint", moment, place]
                variants.append(variant)
    return variants


def request_variants(
    request: dict, target: dict, joint_ref: dict, segment: dict, persons: int, given: bool
) -> list[dict]:
    """The whole request schemas for one person count (`given`: persons present, else absent and 1): one
    with a text (and duration), one with segments."""
    variant = {key: copy.deepcopy(value) for key, value in request.items() if key != "oneOf"}
    properties = variant["properties"]
    if given:
        properties["persons"] = {**properties["persons"], "const": persons}
        variant["required"] = [*variant.get("required", []), "persons"]
    else:
        properties.pop("persons")
    texts = {**present(properties["person_texts"]), "minItems": persons, "maxItems": persons}
    properties["person_texts"] = nullable(texts)
    properties["targets"] = {**properties["targets"], "items": {"anyOf": target_variants(target, joint_ref, persons)}}
    with_text = copy.deepcopy(variant)
    with_text["properties"].update(text=present(properties["text"]), segments={"type": "null"})
    with_text["required"] = [*variant.get("required", []), "text"]
    one_segment = copy.deepcopy(segment)
    one_segment["properties"]["person_texts"] = nullable(texts)
    with_segments = copy.deepcopy(variant)
    with_segments["properties"].update(
        segments={**present(properties["segments"]), "items": one_segment},
        text={"type": "null"},
        person_texts={"type": "null"},
    )
    with_segments["properties"].pop("duration")
    with_segments["required"] = [*variant.get("required", []), "segments"]
    with_segments["not"] = {"required": ["duration"]}
    return [with_text, with_segments]


def openapi_with_limits(app: FastAPI, settings: Settings) -> dict:
    if app.openapi_schema is not None:
        return app.openapi_schema
    schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    request = copy.deepcopy(schema["components"]["schemas"]["MotionRequest"])
    request["properties"]["persons"]["maximum"] = settings.max_persons
    present(request["properties"]["steps"])["maximum"] = settings.max_steps
    request["properties"]["duration"]["maximum"] = settings.max_duration
    components = schema["components"]["schemas"]
    target, joint_ref, segment = components["Target"], components["JointRef"], components["Segment"]
    variants = [
        variant
        for persons, given in [(1, False), *((n, True) for n in range(1, settings.max_persons + 1))]
        for variant in request_variants(request, target, joint_ref, segment, persons, given)
    ]
    components["MotionRequest"] = {
        "title": request["title"],
        "description": request.get("description", ""),
        "anyOf": variants,
    }
    if not settings.api_keys:  # this server asks for no key: the contract names none
        schema["components"].pop("securitySchemes", None)
        for path in schema["paths"].values():
            for operation in path.values():
                operation.pop("security", None)
                for code in ("401", "403"):
                    operation["responses"].pop(code, None)
    app.openapi_schema = schema
    return schema
