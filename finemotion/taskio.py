"""Reading and writing task files (docs/DESIGN.md §2: a task's canonical proto3 JSON)."""

from __future__ import annotations

import os
from typing import Union

from google.protobuf import json_format

from finemotion.v1 import task_pb2
from finemotion.core.task import Task
from finemotion.taskmodel import FieldViolation, Limits, TaskValidationError, parse_task_json


def load_task(path: Union[str, os.PathLike], limits: Limits = Limits()) -> tuple[task_pb2.Task, Task]:
    """Read, validate and convert a task file.

    Parameters
    ----------
    path : str or path-like
        A JSON task file.
    limits : Limits, optional
        Size limits to enforce.

    Returns
    -------
    (finemotion.v1.Task, finemotion.core.task.Task)

    Raises
    ------
    TaskValidationError
        If the file cannot be read (field ``task``, "cannot read file: ..."),
        is not valid JSON (with line and column) or is not a valid task.
        The error's ``source`` is the path.
    """
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise TaskValidationError([FieldViolation("task", f"cannot read file: {e}")], source=str(path)) from None
    try:
        return parse_task_json(text, limits)
    except TaskValidationError as e:
        raise TaskValidationError(e.violations, source=str(path)) from None


def task_to_json(msg: task_pb2.Task) -> str:
    """Return the canonical JSON form of a task message, newline-terminated."""
    return json_format.MessageToJson(msg, indent=2) + "\n"
