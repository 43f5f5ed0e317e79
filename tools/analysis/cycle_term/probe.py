# python tools/analysis/cycle_term/probe.py  (CPU, 2 min): output in docs/results/2026-12-16-cycle-term/output.txt
# Why exp(-e_cycle) ~ 1: the cycle p_r -> r2h -> h2r passes a 17-d robot pose through a 23-d human pose.
import torch
from crossloco.config import MapperConfig, NetworkConfig
from crossloco.learn.mappers import Mappers, MapperTrainer
torch.manual_seed(0); torch.set_num_threads(1)
n = 8192
p_r = torch.randn(n, 17)
for name, p_h in [("p_h independent of p_r", torch.randn(n, 23)), ("p_h = linear(p_r)", p_r @ torch.randn(17, 23))]:
    m = Mappers(NetworkConfig(mapper_hidden=(256, 256, 256)))
    tr = MapperTrainer(m, MapperConfig(num_epochs=5, num_mini_batches=8))
    for it in range(60):
        out = tr.update(p_h, p_r)
    e_r2h, e_cyc = m.errors(p_h, p_r)
    print(f"{name:26s} e_r2h {e_r2h.mean():.3f} (exp {torch.exp(-e_r2h).mean():.3f})  e_cycle {e_cyc.mean():.4f} (exp {torch.exp(-e_cyc).mean():.3f})")
