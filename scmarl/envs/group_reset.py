"""Partial resets of a multi-group env: one ``"_reset"`` mask per group (:class:`GroupResetMixin`).

TorchRL's ``EnvBase`` plumbing of partial resets, as of **torchrl 0.14.1**, derives the reset
keys from the done keys and, for an env whose root also has done flags, writes only the root
mask. An env with a reward per group wants one reset key per reward key, and every level's mask
filled in from whichever were given. The overrides below are the whole of that plumbing; they
follow ``EnvBase.reset_keys``, ``EnvBase.done_keys_groups``, ``EnvBase.any_done`` and
``EnvBase._reset_proc_data`` of that version (and use its ``_update_during_reset``), so a newer
torchrl release is checked here, in one place.

The env mixing it in provides ``reward_keys`` (one ``(group, "reward")`` per group),
``batch_size`` (one dimension) and ``group_size(group)``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs.utils import _update_during_reset

#: Name of the partial-reset mask, at the root and in every group (TorchRL's ``"_reset"``).
RESET_KEY = "_reset"


class GroupResetMixin:
    """Reset keys ``(group, "_reset")`` per reward key, and masks completed on every level."""

    @property
    def reset_keys(self) -> list[tuple[str, str]]:
        """One partial-reset key per group, in the order of :attr:`reward_keys`.

        TorchRL derives reset keys from the done keys, which would give the root ``"_reset"``
        next to the groups' (M + 2 keys against M + 1 rewards in the groups layout), so
        ``RewardSum(in_keys=env.reward_keys, reset_keys=env.reset_keys)`` could not pair them.
        Here every reward key ``(group, "reward")`` has the reset key ``(group, "_reset")``.
        The root ``"_reset"`` ``[B, 1]`` is still accepted, and the root entries (flags,
        diagnostics) are still merged by it: a reset fills in the masks of every level from
        whichever are given (all groups of a field reset together). A ``TransformedEnv`` of
        this env computes its own reset keys (root first); pass this env's
        (``tenv.base_env.reset_keys``) to ``RewardSum`` there, or none.

        Examples:
            >>> from scmarl.envs import IrrigationEnv, IrrigationEnvConfig
            >>> env = IrrigationEnv(config=IrrigationEnvConfig(episode_days=2), seed=0,
            ...                     zone_layout="stacked")
            >>> env.reset_keys
            [('coordinator', '_reset'), ('zones', '_reset')]
            >>> env.reward_keys
            [('coordinator', 'reward'), ('zones', 'reward')]
        """
        return [(*key[:-1], RESET_KEY) for key in self.reward_keys]

    @property
    def done_keys_groups(self) -> list[list[tuple[str, str]]]:
        """The done keys of each group, aligned with :attr:`reset_keys` (no root entry)."""
        groups = {tuple(keys[0][:-1]): keys for keys in super().done_keys_groups}
        return [groups[tuple(key[:-1])] for key in self.reset_keys]

    def _all_reset_keys(self) -> list:
        """Root ``"_reset"`` first, then the groups' (TorchRL's own order of reset keys)."""
        return [RESET_KEY, *self.reset_keys]

    def _complete_reset_masks(self, tensordict: TensorDictBase) -> Tensor | None:
        """Write the reset mask of every level from the ones given; the root mask ``[B, 1]``.

        A root mask is copied to every group (expanded to ``[B, n_agents, 1]``); group masks
        without a root one give the root mask as their union over groups and agents. Returns
        ``None`` (a full reset) when no mask is given.
        """
        b = self.batch_size[0]
        root = tensordict.get(RESET_KEY, None)
        if root is None:
            masks = [tensordict.get(k, None) for k in self.reset_keys]
            masks = [m.reshape(b, -1).any(-1) for m in masks if m is not None]
            if not masks:
                return None
            root = torch.stack(masks, -1).any(-1, keepdim=True)
            tensordict.set(RESET_KEY, root)
        root = root.reshape(b, -1).any(-1, keepdim=True)
        for key in self.reset_keys:
            if tensordict.get(key, None) is None:
                shape = (b, self.group_size(key[0]), 1)
                tensordict.set(key, root.unsqueeze(-1).expand(shape).clone())
        return root

    def any_done(self, tensordict: TensorDictBase) -> bool:
        """Whether any field is done; writes the ``"_reset"`` mask of the root and every group.

        EnvBase writes only the root mask when the root has done flags; the reset keys of this
        env are the groups' (:attr:`reset_keys`), so their masks are written too.
        """
        done = super().any_done(tensordict)
        if done:
            self._complete_reset_masks(tensordict)
        return done

    def _reset_proc_data(
        self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # As EnvBase's, but the reset data are merged level by level from the root down (the
        # root holds the diagnostics and root flags), whichever reset masks were passed.
        self._complete_done(self.full_done_spec, tensordict_reset)
        if tensordict is not None:
            self._complete_reset_masks(tensordict)
        self._reset_check_done(tensordict, tensordict_reset)
        if tensordict is None:
            return tensordict_reset
        return _update_during_reset(tensordict_reset, tensordict, self._all_reset_keys())
