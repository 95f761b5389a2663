"""uvt.data.resumable: the MVAE's ShuffledBatches draws what its old BatchSampler(RandomSampler) drew,
a loader continues an epoch from its state, and workers are seeded by epoch, not by loader age."""

import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler

from uvt.data.resumable import ResumableLoader, SeededSampler, ShuffledBatches


def test_shuffled_batches_draw_as_random_sampler_did():
    for n, bs, drop in ((23, 5, True), (23, 5, False), (8, 8, False)):
        old = BatchSampler(RandomSampler(range(n), generator=torch.Generator().manual_seed(7)), bs, drop_last=drop)
        new = ShuffledBatches(n, bs, drop_last=drop, seed=7)
        assert [list(old) for _ in range(4)] == [list(new) for _ in range(4)], (n, bs, drop)
        assert len(old) == len(new)


def test_a_loader_continues_its_epoch_from_its_state():
    class Items(Dataset):
        def __len__(self):
            return 10

        def __getitem__(self, idx):
            return torch.tensor(idx[0])

    def loader():
        return ResumableLoader(Items(), batch_size=3, seed=1, sampler=SeededSampler(10, 1, shuffle=True))

    a = loader()
    a.sampler.set_epoch(2)
    whole = [b.tolist() for b in a]
    a.batches_done = 2
    b = loader()
    b.load_state_dict(a.state_dict())
    assert [x.tolist() for x in b] == whole[2:]
    a.batches_done = len(whole)          # an epoch's last batch done: the next epoch, whole
    c = loader()
    c.load_state_dict(a.state_dict())
    a.sampler.set_epoch(3)
    assert [x.tolist() for x in c] == [x.tolist() for x in a]


class Draws(Dataset):
    """Each item is a draw from the worker's global torch RNG."""

    def __len__(self):
        return 8

    def __getitem__(self, idx):
        return torch.rand(1)


def test_workers_are_seeded_by_epoch_not_by_when_the_loader_was_made():
    def epoch_draws(loader, epoch):
        loader.sampler.set_epoch(epoch)
        return torch.cat(list(loader))

    def make():
        return ResumableLoader(Draws(), batch_size=2, seed=3, num_workers=2, sampler=SeededSampler(8, 3, shuffle=True),
                               generator=torch.Generator().manual_seed(3))

    old = make()
    for e in (0, 1):
        epoch_draws(old, e)
    assert torch.equal(epoch_draws(old, 2), epoch_draws(make(), 2))
    assert not torch.equal(epoch_draws(make(), 1), epoch_draws(make(), 2))
    # what this replaces: a loader's workers seeded from its generator, one draw per iterator
    plain = DataLoader(Draws(), batch_size=2, num_workers=2, generator=torch.Generator().manual_seed(3))
    first = torch.cat(list(plain))
    assert not torch.equal(first, torch.cat(list(plain)))
