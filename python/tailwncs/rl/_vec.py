"""What the vector environments share of SB3's ``VecEnv`` contract: one object holds every
environment, so attributes and methods are its own for every index."""

from __future__ import annotations

from typing import Any


class VecEnvAttrs:
    """``get_attr``, ``set_attr``, ``env_method``, ``env_is_wrapped`` and ``close`` of a vector
    environment whose environments live in one object (nothing is wrapped, nothing to close)."""

    num_envs: int

    def close(self) -> None:
        pass

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
