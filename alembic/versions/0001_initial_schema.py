"""initial schema

Revision ID: 0001
Revises: 
Create Date: 2026-12-12 13:26:24.376875
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0001'
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('api_tokens',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.Column('role', sa.String(length=16), nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('prefix', sa.String(length=12), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('revoked_at', sa.DateTime(timezone=True), nullable=True),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('token_hash')
    )
    op.create_table('audit_log',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('actor', sa.String(length=64), nullable=False),
    sa.Column('action', sa.String(length=32), nullable=False),
    sa.Column('target', sa.String(length=64), nullable=True),
    sa.Column('detail', sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('audit_log', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_audit_log_action'), ['action'], unique=False)

    op.create_table('events',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('type', sa.String(length=32), nullable=False),
    sa.Column('data', sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint('id')
    )
    op.create_table('key_values',
    sa.Column('key', sa.String(length=64), nullable=False),
    sa.Column('value', sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint('key')
    )
    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('spec', sa.JSON(), nullable=False),
    sa.Column('rig_mode', sa.String(length=64), nullable=False),
    sa.Column('software_version', sa.String(length=32), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('channels', sa.JSON(), nullable=False),
    sa.Column('sample_rate_hz', sa.Float(), nullable=False),
    sa.Column('n_samples', sa.Integer(), nullable=False),
    sa.Column('gaps', sa.JSON(), nullable=False),
    sa.Column('tags', sa.JSON(), nullable=False),
    sa.Column('note', sa.Text(), nullable=True),
    sa.Column('controller', sa.String(length=16), nullable=True),
    sa.Column('stiffness_mode', sa.String(length=16), nullable=True),
    sa.Column('link_mode', sa.String(length=8), nullable=True),
    sa.Column('covering', sa.String(length=8), nullable=True),
    sa.Column('target_angle_rad', sa.Float(), nullable=True),
    sa.Column('v_max_rad_s', sa.Float(), nullable=True),
    sa.Column('a_max_rad_s2', sa.Float(), nullable=True),
    sa.Column('j_max_rad_s3', sa.Float(), nullable=True),
    sa.Column('impact_speed_m_s', sa.Float(), nullable=True),
    sa.Column('seed', sa.Integer(), nullable=True),
    sa.Column('duration_s', sa.Float(), nullable=True),
    sa.Column('hic15', sa.Float(), nullable=True),
    sa.Column('hic15_first_phase', sa.Float(), nullable=True),
    sa.Column('peak_force_n', sa.Float(), nullable=True),
    sa.Column('peak_head_accel_g', sa.Float(), nullable=True),
    sa.Column('tip_deflection_rms_mm', sa.Float(), nullable=True),
    sa.Column('tracking_error_rms_rad', sa.Float(), nullable=True),
    sa.Column('tracking_error_max_rad', sa.Float(), nullable=True),
    sa.Column('peak_speed_rad_s', sa.Float(), nullable=True),
    sa.Column('peak_torque_nm', sa.Float(), nullable=True),
    sa.Column('metrics_extra', sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_runs_controller'), ['controller'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_covering'), ['covering'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_created_at'), ['created_at'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_hic15'), ['hic15'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_impact_speed_m_s'), ['impact_speed_m_s'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_kind'), ['kind'], unique=False)
        batch_op.create_index('ix_runs_kind_controller_psi', ['kind', 'controller', 'tip_deflection_rms_mm'], unique=False)
        batch_op.create_index('ix_runs_kind_covering_hic15', ['kind', 'covering', 'hic15'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_link_mode'), ['link_mode'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_peak_force_n'), ['peak_force_n'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_status'), ['status'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_tip_deflection_rms_mm'), ['tip_deflection_rms_mm'], unique=False)

    op.create_table('queue_items',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('position', sa.Integer(), nullable=True),
    sa.Column('state', sa.String(length=16), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('spec', sa.JSON(), nullable=False),
    sa.Column('batch_id', sa.String(length=36), nullable=True),
    sa.Column('submitted_by', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('progress', sa.Float(), nullable=False),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('run_id', sa.Integer(), nullable=True),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('queue_items', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_queue_items_batch_id'), ['batch_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_queue_items_position'), ['position'], unique=False)
        batch_op.create_index(batch_op.f('ix_queue_items_state'), ['state'], unique=False)

    op.create_table('run_chunks',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('seq', sa.Integer(), nullable=False),
    sa.Column('start_index', sa.Integer(), nullable=False),
    sa.Column('n', sa.Integer(), nullable=False),
    sa.Column('data', sa.LargeBinary(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'seq')
    )


def downgrade() -> None:
    op.drop_table('run_chunks')
    with op.batch_alter_table('queue_items', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_queue_items_state'))
        batch_op.drop_index(batch_op.f('ix_queue_items_position'))
        batch_op.drop_index(batch_op.f('ix_queue_items_batch_id'))

    op.drop_table('queue_items')
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_runs_tip_deflection_rms_mm'))
        batch_op.drop_index(batch_op.f('ix_runs_status'))
        batch_op.drop_index(batch_op.f('ix_runs_peak_force_n'))
        batch_op.drop_index(batch_op.f('ix_runs_link_mode'))
        batch_op.drop_index('ix_runs_kind_covering_hic15')
        batch_op.drop_index('ix_runs_kind_controller_psi')
        batch_op.drop_index(batch_op.f('ix_runs_kind'))
        batch_op.drop_index(batch_op.f('ix_runs_impact_speed_m_s'))
        batch_op.drop_index(batch_op.f('ix_runs_hic15'))
        batch_op.drop_index(batch_op.f('ix_runs_created_at'))
        batch_op.drop_index(batch_op.f('ix_runs_covering'))
        batch_op.drop_index(batch_op.f('ix_runs_controller'))

    op.drop_table('runs')
    op.drop_table('key_values')
    op.drop_table('events')
    with op.batch_alter_table('audit_log', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_audit_log_action'))

    op.drop_table('audit_log')
    op.drop_table('api_tokens')
