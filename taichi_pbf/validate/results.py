"""What a validation case returns: its checks (a value against a limit) and what it wrote. The
vocabulary the cases and the runner share, so neither imports the other for it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Check:
    case: str
    name: str
    value: float
    limit: float
    passed: bool
    note: str = ""


@dataclass
class CaseResult:
    checks: list[Check]
    files: list[str]  # written into the output folder
    data: tuple  # what the report's section of the case shows (report.py)
