# python tools/analysis/cycle_term/probe_gradients.py  (CPU, ~4 min): output in docs/results/2026-12-16-cycle-term/output_gradients.txt
# probe.py's pairs with both cycle gradients (MapperConfig.cycle_gradient): does exp(-e_cycle) still close to ~1
# when p_h carries nothing of p_r?
import torch
from crossloco.config import MapperConfig, NetworkConfig
from crossloco.learn.mappers import Mappers, MapperTrainer
torch.set_num_threads(1)
n = 8192
for cycle_gradient in ("joint", "stop"):
    torch.manual_seed(0)
    p_r = torch.randn(n, 17)
    for name, p_h in [("p_h independent of p_r", torch.randn(n, 23)), ("p_h = linear(p_r)", p_r @ torch.randn(17, 23))]:
        m = Mappers(NetworkConfig(mapper_hidden=(256, 256, 256)))
        tr = MapperTrainer(m, MapperConfig(num_epochs=5, num_mini_batches=8, cycle_gradient=cycle_gradient))
        for it in range(60):
            tr.update(p_h, p_r)
        e_r2h, e_cyc = m.errors(p_h, p_r)
        print(f"{cycle_gradient:5s} {name:26s} e_r2h {e_r2h.mean():.3f} (exp {torch.exp(-e_r2h).mean():.3f})  "
              f"e_cycle {e_cyc.mean():.4f} (exp {torch.exp(-e_cyc).mean():.3f})", flush=True)
