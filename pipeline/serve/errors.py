"""The service's refusals (serve/app.py, serve/assign.py): one JSON body {"detail": [{"field", "message"}]}
naming each bad field by its place in the body ("body[2].pending"), quoting at most EXCERPT characters of the
client's input, always encodable."""
from __future__ import annotations

from fastapi.responses import JSONResponse


def field_name(loc) -> str:
    """("body", 2, "pending") -> "body[2].pending"."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


EXCERPT = 80        # characters of the client's own input an error message quotes at most


def printable(text: str) -> str:
    """`text` with what UTF-8 cannot carry (a lone surrogate such as "\\ud800") written as its escape, so
    that an answer quoting the client's input can always be encoded."""
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def excerpt(value) -> str:
    """repr(value), cut to EXCERPT characters: a 50 MB string is quoted by its start and its length."""
    if isinstance(value, str) and len(value) > EXCERPT:
        return printable(f"{value[:EXCERPT]!r}... ({len(value)} characters)")
    text = repr(value)
    return printable(text if len(text) <= EXCERPT else f"{text[:EXCERPT]}... ({len(text)} characters)")


def refused(errors: list[tuple[str, str]], status: int = 422, headers: dict | None = None) -> JSONResponse:
    """The refusal's JSON answer; every field and message made encodable and cut to a screen's worth."""
    detail = [{"field": printable(f)[:200], "message": printable(m)[:400]} for f, m in errors]
    return JSONResponse({"detail": detail}, status_code=status, headers=headers)


def pydantic_errors(exc, prefix: tuple = (), expected: str = "a state object or a list of them") -> list[tuple[str, str]]:
    out = []
    for e in exc.errors():
        if e["type"] == "json_invalid":              # FastAPI puts the character position in the location
            out.append(("body", f"not valid JSON ({e.get('ctx', {}).get('error', e['msg'])} at character "
                                f"{e['loc'][-1]}); expected {expected}"))
        elif e["type"] == "missing":
            out.append((field_name(prefix + tuple(e["loc"])), f"{e['msg']}; expected it"))
        else:
            out.append((field_name(prefix + tuple(e["loc"])), f"{e['msg']} (found {excerpt(e['input'])})"))
    return out
