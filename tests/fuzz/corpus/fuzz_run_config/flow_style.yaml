{train: {utd: 2, batch: 8, overlap: true}, critic: {hidden_sizes: [8, 8], activation: silu}, search: {n: 4, depth: 2, critic: lcb(1.5), select: softmax(0.5)}}
