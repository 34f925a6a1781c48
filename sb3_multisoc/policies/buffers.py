"""A drop-in rollout buffer for RecurrentPPO that builds each minibatch's padded sequences in one gather.

sb3-contrib's :class:`~sb3_contrib.common.recurrent.buffers.RecurrentDictRolloutBuffer` cuts a minibatch
into sequences (at episode starts and sub-env changes) and pads them with one ``th.tensor`` per sequence
and per array, then ``pad_sequence``: with 80 sub-envs that is thousands of small copies per minibatch, about
a tenth of a compact MultiSoc PPO update. :class:`BatchedRecurrentDictRolloutBuffer` computes the same
padded layout as an index array once per minibatch and gathers every array with it; the samples are equal
element for element (tested). :class:`BatchedSequencesCallback` installs it in a RecurrentPPO.
"""

from __future__ import annotations

import numpy as np
import torch as th
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, create_sequencers
from sb3_contrib.common.recurrent.type_aliases import RecurrentDictRolloutBufferSamples, RNNStates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize


class BatchedRecurrentDictRolloutBuffer(RecurrentDictRolloutBuffer):
    """:class:`~sb3_contrib.common.recurrent.buffers.RecurrentDictRolloutBuffer` with batched padding.

    Same constructor, same sequences, same minibatch order and the same samples as its parent; only
    :meth:`_get_samples` differs, gathering each array once through a ``(n_seq, max_length)`` index of the
    flattened buffer (padding rows are zeros, as ``pad_sequence`` makes them).
    """

    def _get_samples(
        self,
        batch_inds: np.ndarray,
        env_change: np.ndarray,
        env: VecNormalize | None = None,
    ) -> RecurrentDictRolloutBufferSamples:
        # the parent sets these attributes too; keep them for code that reads them
        self.seq_start_indices, self.pad, self.pad_and_flatten = create_sequencers(
            self.episode_starts[batch_inds], env_change[batch_inds], self.device
        )
        starts = self.seq_start_indices
        lengths = np.diff(np.append(starts, len(batch_inds)))  # the last sequence runs to the batch's end
        max_length = int(lengths.max())
        steps = np.arange(max_length)
        valid = steps[None, :] < lengths[:, None]  # (n_seq, max_length)
        rows = batch_inds[np.where(valid, starts[:, None] + steps[None, :], 0)].reshape(-1)
        padding = ~valid.reshape(-1)

        def gather(array: np.ndarray) -> th.Tensor:
            """(padded_batch_size, ...) rows of a flattened buffer array, zeros on padding."""
            out = array[rows]
            out[padding] = 0
            return th.from_numpy(out).to(self.device)

        start_rows = batch_inds[starts]
        # (n_envs * n_steps, n_layers, dim) -> (n_layers, n_seq, dim)
        lstm_states_pi = (
            self.to_torch(self.hidden_states_pi[start_rows].swapaxes(0, 1)).contiguous(),
            self.to_torch(self.cell_states_pi[start_rows].swapaxes(0, 1)).contiguous(),
        )
        lstm_states_vf = (
            self.to_torch(self.hidden_states_vf[start_rows].swapaxes(0, 1)).contiguous(),
            self.to_torch(self.cell_states_vf[start_rows].swapaxes(0, 1)).contiguous(),
        )
        mask = (~padding).astype(self.returns.dtype)  # (padded_batch_size,), as pad_and_flatten
        return RecurrentDictRolloutBufferSamples(
            observations={key: gather(obs) for key, obs in self.observations.items()},
            actions=gather(self.actions),
            old_values=gather(self.values).flatten(),
            old_log_prob=gather(self.log_probs).flatten(),
            advantages=gather(self.advantages).flatten(),
            returns=gather(self.returns).flatten(),
            lstm_states=RNNStates(lstm_states_pi, lstm_states_vf),
            episode_starts=gather(self.episode_starts).flatten(),
            mask=th.from_numpy(mask).to(self.device),
        )


class BatchedSequencesCallback(BaseCallback):
    """Give a RecurrentPPO the :class:`BatchedRecurrentDictRolloutBuffer` at the start of ``learn``.

    RecurrentPPO builds its rollout buffer itself (and again on ``load``); the buffer is emptied before every
    rollout, so replacing it before the first one changes nothing but the speed of the updates.

    :param verbose: verbosity
    """

    def _init_callback(self) -> None:
        buffer = self.model.rollout_buffer
        if not isinstance(buffer, RecurrentDictRolloutBuffer):
            raise ValueError(
                f"BatchedSequencesCallback needs RecurrentPPO with a Dict observation space; the model's rollout "
                f"buffer is a {type(buffer).__name__}"
            )
        if type(buffer) is not BatchedRecurrentDictRolloutBuffer:
            self.model.rollout_buffer = BatchedRecurrentDictRolloutBuffer(
                buffer.buffer_size,
                buffer.observation_space,
                buffer.action_space,
                buffer.hidden_state_shape,
                buffer.device,
                gae_lambda=buffer.gae_lambda,
                gamma=buffer.gamma,
                n_envs=buffer.n_envs,
            )

    def _on_step(self) -> bool:
        return True
