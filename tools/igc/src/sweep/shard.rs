//! `--shard K/N`: the flights with `index % N == K - 1`, so that N processes (a Slurm job
//! array, a Kubernetes indexed Job) fly the sweep between them.

/// One of `n` parts of a sweep, `k` from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This part, 1 to `n`.
    pub k: u64,
    /// Parts in all.
    pub n: u64,
}

impl Shard {
    /// The whole sweep.
    pub const WHOLE: Shard = Shard { k: 1, n: 1 };

    /// `K/N` as a command line gives it.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let parsed = s.split_once('/').and_then(|(k, n)| {
            Some((k.trim().parse::<u64>().ok()?, n.trim().parse::<u64>().ok()?))
        });
        match parsed {
            Some((k, n)) if n >= 1 && (1..=n).contains(&k) => Ok(Shard { k, n }),
            Some((k, n)) => Err(format!("{k}/{n}: K must be from 1 to N (N at least 1)")),
            None => Err(format!("{s:?}: expected K/N, e.g. 1/4")),
        }
    }

    /// The sweep's index of this shard's `j`-th flight.
    pub fn flight(&self, j: u64) -> u64 {
        self.k - 1 + j * self.n
    }

    /// Flights of a sweep of `total` in this shard.
    pub fn len(&self, total: u64) -> u64 {
        let first = self.k - 1;
        if total <= first {
            0
        } else {
            (total - first).div_ceil(self.n)
        }
    }
}
