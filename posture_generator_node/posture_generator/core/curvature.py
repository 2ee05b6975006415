"""Second derivatives of body-attached quantities at one configuration, for Ipopt's exact Hessian.

Derivatives are taken along the world joint columns S_l = (v_l, w_l) of Pinocchio's Jacobian
(data.J), as the first derivatives of the constraint blocks are. The one rule behind every
formula here is how a column moves with the others, D_m S_l = [m moves l] ad(S_m) S_l:
a point p on a body changes by D_l p = v_l + w_l x p (a direction a by w_l x a) for each dof l
that moves the body, and its second derivative follows as

    D_m D_l p = moves_l [moves(l, m) (w_m x u_l - w_l x u_m) + moves_m w_l x u_m],
    u_l = v_l + w_l x p (unmasked).

K[m, l] = D_m D_l is "ordered": for the dofs of one free-flyer joint it differs from its
transpose by a term proportional to the gradient; the NLP symmetrises and adds the chain rule of
its free-flyer parametrisation (nlp.py), so that the Hessian it hands Ipopt is exact.
"""
import numpy as np


def cross(a, b):
    """a x b along the last axis, broadcasting (numpy.cross is slow on small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


class Curvature:
    """The columns and the `moves` relation of one configuration, and the second-order rules."""

    def __init__(self, kin):
        self.lin = np.ascontiguousarray(kin.columns[:3].T)   # nv x 3: v_l
        self.ang = np.ascontiguousarray(kin.columns[3:].T)   # nv x 3: w_l
        self.moves_t = kin.system.dof_moves.T.astype(float)  # [m, l] = m moves l

    def velocities(self, items, is_point):
        """u[p, l] = v_l + w_l x p for points, w_l x a for directions (P x nv x 3, unmasked)."""
        u = cross(self.ang[None], items[:, None, :])
        if is_point:
            u = u + self.lin[None]
        return u

    def first(self, items, masks, is_point):
        """D_l of each item (P x nv x 3): zero for dofs that do not move its body."""
        return self.velocities(items, is_point) * masks[:, :, None]

    def weighted(self, items, masks, weights, is_point):
        """K[m, l] = sum_p weights_p . D_m D_l item_p, items attached to bodies given by masks."""
        u = self.velocities(items, is_point)
        turned = cross(weights[:, None, :], self.ang[None])             # c_p x w_m
        x = np.einsum("pmc,plc->pml", turned, u)                        # c_p . (w_m x u_l)
        swapped = x.transpose(0, 2, 1)                                  # c_p . (w_l x u_m)
        along = np.einsum("pl,pml->ml", masks, x - swapped) * self.moves_t
        both = masks[:, :, None] * masks[:, None, :]
        return along + np.einsum("pml,pml->ml", both, swapped)

    def products(self, first, second):
        """K of sum_p a_p . b_p, with first = (a, masks, is_point) and second likewise."""
        a, mask_a, a_is_point = first
        b, mask_b, b_is_point = second
        k = self.weighted(a, mask_a, b, a_is_point) + self.weighted(b, mask_b, a, b_is_point)
        du_a = self.first(a, mask_a, a_is_point)
        du_b = self.first(b, mask_b, b_is_point)
        outer = np.einsum("pmc,plc->ml", du_a, du_b)
        return k + outer + outer.T

    def twist_of(self, weights):
        """(v, w) = sum_i weights_i S_i."""
        return weights @ self.lin, weights @ self.ang

    def ad(self, twist_lin, twist_ang, other_lin, other_ang):
        """ad(S) S' for spatial motion vectors, broadcasting: (w x v' + v x w', w x w')."""
        return (cross(twist_ang, other_lin) + cross(twist_lin, other_ang),
                cross(twist_ang, other_ang))

    def suffix(self, weights):
        """R_l = sum_i moves(i, l) weights_i S_i: the weighted columns that dof l moves."""
        return self.moves_t @ (weights[:, None] * self.lin), self.moves_t @ (weights[:, None] * self.ang)


def wrench_on_twist(curv, deeper, signed_y, points, forces, mask_a):
    """Second derivatives of psi = sum_k f_k . (J_{p_k} y~), the torque term of contact forces.

    psi = T . W with T = sum_i y~_i S_i and W = (F, M) the wrench of the world-fixed forces f_k at
    the points p_k of body A (mask_a). Returns K (nv x nv, ordered) and, for each corner k, the
    cross derivative d/df_k D_l psi (4 x nv x 3).
    """
    lin, ang = curv.lin, curv.ang
    total_force = forces.sum(0)
    moment = cross(points, forces).sum(0)
    pi = points.T @ forces                                   # sum_k p_k f_k^T
    lam = pi - np.trace(pi) * np.eye(3)
    t_lin, t_ang = curv.twist_of(signed_y)
    r_lin, r_ang = curv.suffix(signed_y)
    d_lin, d_ang = curv.ad(lin, ang, r_lin, r_ang)          # D_l T
    mu = (cross(lin, total_force) + ang @ lam.T) * mask_a[:, None]   # D_l M (D_l F = 0)
    moves_t = curv.moves_t
    # W . [moves(l, m)] ad(ad(S_m) S_l) R_l
    g = cross(r_lin, total_force) + cross(r_ang, moment)
    h = cross(r_ang, total_force)
    k = (ang @ (cross(ang, g) + cross(lin, h)).T + lin @ cross(ang, h).T) * moves_t
    # W . ad(S_l) ad(S_m) Q_lm with Q_lm = R of the deeper of l and m
    v_force = cross(total_force, ang)                        # F x w_l
    v_moment = cross(total_force, lin) + cross(moment, ang)  # F x v_l + M x w_l
    q_lin = np.where(deeper[..., None] >= 0, r_lin[deeper], 0.0)   # [l, m]
    q_ang = np.where(deeper[..., None] >= 0, r_ang[deeper], 0.0)
    k += (np.einsum("lmc,lmc->ml", cross(v_force[:, None, :], ang[None]), q_lin)
          + np.einsum("lmc,lmc->ml", cross(v_force[:, None, :], lin[None])
                      + cross(v_moment[:, None, :], ang[None]), q_ang))
    # (D_l T) . (D_m W) + (D_m T) . (D_l W)
    outer = d_ang @ mu.T
    k += outer + outer.T
    # T . D_m D_l W, W's moment moving with A's points
    e = cross(total_force, t_ang)
    t = lam.T @ t_ang
    along = (ang @ cross(lin, e).T + lin @ cross(ang, e).T + ang @ cross(ang, t).T) * moves_t
    pi_w = ang @ pi.T                                        # (Pi w_l) per row l
    own = (np.outer(lin @ t_ang, ang @ total_force)
           + ang @ cross(pi_w, t_ang).T
           - np.outer(lin @ total_force + ang @ moment, ang @ t_ang)) * mask_a[:, None]
    k += (along + own) * mask_a[None, :]
    # d/df_k D_l psi = D_l v~ + D_l w~ x p_k + w~ x D_l p_k
    moving = (lin[None] + cross(ang[None], points[:, None, :])) * mask_a[None, :, None]
    cross_terms = d_lin[None] + cross(d_ang[None], points[:, None, :]) + cross(t_ang, moving)
    return k, cross_terms
