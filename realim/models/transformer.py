"""TR, the paper's transformer baseline: history poses -> future poses (and, alone, the future path).

The authors' `PoseTransformer` (models/vit.py) was not released, so this one is realim's: each history frame
is a token (its root-relative pose and root (x, y), linearly embedded), each future frame a learned query
token, plus learned position embeddings; a pre-norm transformer encoder runs over all of them and a linear
head reads the future tokens. Alone (`tr`) it predicts the root (x, y) too; behind PathNet (`pathnet-tr`, the
paper's PathNet+TR) the query tokens also embed the given path and only relative poses come out.
"""

import torch
from torch import Tensor, nn

from realim.format.skeleton import ROOT
from realim.models.config import TransformerConfig
from realim.models.frames import root_relative

__all__ = ["PoseTransformer"]


class PoseTransformer(nn.Module):
    """Transformer encoder over history tokens and future query tokens.

    Args:
        config: widths.
        joints: joints per pose J.
        history: history frames H.
        future: future frames F.
        path_conditioned: True when a path is given (PathNet+TR); False when TR predicts the path itself.
    """

    def __init__(
        self, config: TransformerConfig, *, joints: int, history: int, future: int, path_conditioned: bool
    ) -> None:
        super().__init__()
        self.joints, self.future, self.path_conditioned = joints, future, path_conditioned
        self.embed_history = nn.Linear(3 * joints + 2, config.width)
        self.embed_path = nn.Linear(2, config.width) if path_conditioned else None
        self.query = nn.Parameter(torch.zeros(future, config.width))
        self.position = nn.Parameter(torch.zeros(history + future, config.width))
        nn.init.normal_(self.query, std=0.02)
        nn.init.normal_(self.position, std=0.02)
        layer = nn.TransformerEncoderLayer(
            config.width, config.heads, config.ff_width, config.dropout, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(
            layer, config.layers, norm=nn.LayerNorm(config.width), enable_nested_tensor=False
        )
        self.head = nn.Linear(config.width, 3 * joints + (0 if path_conditioned else 2))

    def forward(self, history: Tensor, path_xy: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Root-relative future poses and the path they follow.

        Args:
            history: (B, H, J, 3) history joints in the actor frame, metres.
            path_xy: (B, F, 2) the future path in the actor frame, metres: required when path-conditioned,
                ignored otherwise.

        Returns:
            (B, F, J, 3) root-relative poses, metres, and (B, F, 2) the path: `path_xy` when path-conditioned,
            the predicted one otherwise.

        Raises:
            ValueError: a path-conditioned transformer got no path.
        """
        b, h = history.shape[:2]
        tokens = torch.cat([root_relative(history).reshape(b, h, -1), history[:, :, ROOT, :2]], dim=-1)
        queries = self.query.expand(b, -1, -1)
        if self.embed_path is not None:
            if path_xy is None:
                msg = "a path-conditioned PoseTransformer follows a path: pass path_xy"
                raise ValueError(msg)
            queries = queries + self.embed_path(path_xy)
        x = torch.cat([self.embed_history(tokens), queries], dim=1) + self.position
        out = self.head(self.encoder(x)[:, h:])
        relative = out[..., : 3 * self.joints].reshape(b, self.future, self.joints, 3)
        if self.embed_path is not None and path_xy is not None:
            return relative, path_xy
        # the root is supervised only as a whole (L_pose): its path is the path head plus the pose's root offset
        return relative, out[..., 3 * self.joints :] + relative[:, :, ROOT, :2]
